"""zebra_crossings:detect — the whole pipeline: OSM + orthophoto → verified, oriented crossings."""

from qgis.core import (
    QgsProcessingException,
    QgsProcessingOutputMultipleLayers,
    QgsProcessingOutputNumber,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterExtent,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterString,
)

from ..qgis_io import (
    absolute_file_path,
    check_gpkg_output,
    extent_bbox_wgs84,
    imagery_from_layer,
    imagery_source,
    load_on_completion,
    optional_number,
    xyz_layer_options,
)
from .base import GPKG_FILE_FILTER, ZebraAlgorithm, library_range
from .orientation import METHODS

MODES = ("intersections", "corridors")
#: The library's ``location_rule`` values of the LOCATION_RULE choices (verify's RULE choices).
LOCATION_RULES = ("sides", "paper")

#: The result layers (zebra_gis.pipeline.LAYER_ORDER, in its order) and their geometry kinds.
LAYERS = {"crossings": "point", "crossing_footprints": "polygon", "crossing_links": "line",
          "intersections": "point", "blocks": "polygon", "roads": "line", "chips": "polygon",
          "osm_crossings": "point"}


class DetectCrossingsAlgorithm(ZebraAlgorithm):
    NAME = "detect"
    STAGES = 4  # reading the OSM file, the blocks, the chips, orienting the kept detections
    DISPLAY = "Detect zebra crossings"
    HELP = (
        "Finds zebra crossings in an orthophoto, guided by the OpenStreetMap road network.<br><br>"
        "The road model (intersections, city blocks) is built from the OSM file; image chips are "
        "cut around every intersection (mode <i>intersections</i>, as in the paper) or along every "
        "carriageway (mode <i>corridors</i>, also finds mid-block crossings); the detector marks "
        "crossing footprints, a classifier scores each one, and each detection is verified by "
        "location (it must lie on the street within one road width of two distinct city blocks, "
        "the paper's Algorithm 1; by default one block on both sides of the street or across a "
        "divided road is enough too: see <i>Location rule</i>). "
        "Each crossing's orientation (walking bearing, stripe bearing, skew to the road) is "
        "estimated from the stripes.<br><br>"
        "Output: one GeoPackage with the layers <b>crossings</b> (points: scores, "
        "<i>cls_valid</i>, <i>loc_valid</i>, <i>verified</i>, bearings, OSM match), "
        "<b>crossing_footprints</b>, <b>crossing_links</b> (block-to-block links), "
        "<b>intersections</b>, <b>blocks</b>, <b>roads</b>, <b>chips</b> and <b>osm_crossings</b>, "
        "all in WGS 84 (EPSG:4326) whatever the orthophoto's CRS, each loaded into the project with "
        "its QGIS style, plus a run_info table.<br><br>"
        "The imagery should be about 10 cm/px (it is resampled to the model's resolution) and "
        "cover the OSM area of interest. OSM data © OpenStreetMap contributors (ODbL)."
    )

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.add_osm_parameter("OSM", optional=True)
        self.add(
            QgsProcessingParameterRasterLayer("IMAGERY", self.tr("Orthophoto"), optional=True),
            "Georeferenced aerial image (GeoTIFF/COG, any CRS) or an XYZ tile layer. Required "
            "unless an XYZ URL is given.",
        )
        self.add(
            QgsProcessingParameterString(
                "XYZ_URL", self.tr("XYZ tile URL template"), optional=True
            ),
            "Instead of a raster layer: a tile URL template with {x}, {y}, {z}, e.g. "
            "https://example.org/ortho/{z}/{x}/{y}.jpg. Used when set.",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterEnum(
                "MODE",
                self.tr("Where to look"),
                options=[self.tr("At intersections"), self.tr("Along streets (corridors)")],
                defaultValue=0,
            ),
            "At intersections: one chip around each street intersection (fast; the paper's method). "
            "Along streets: chips covering every carriageway (slower; also finds mid-block crossings).",
        )
        self.add(
            QgsProcessingParameterEnum(
                "LOCATION_RULE",
                self.tr("Location rule"),
                options=[self.tr("Two blocks, or one block on both sides, or across the carriageways (or to the "
                                 "edge of the OSM data)"),
                         self.tr("Two blocks only (the paper's Algorithm 1)")],
                defaultValue=0,
            ),
            "Which detections are location-valid (loc_valid; the command line's --location-rule "
            "sides or paper). The default also accepts a detection near one block lying on both sides "
            "of the street (a dead end), one whose walk across the street reaches a block on each side "
            "over carriageway only (a divided road), and one with a block on one side and the edge of "
            "the OSM data on the other (loc_rule both_sides, across_carriageways, data_edge); the "
            "paper's Algorithm 1 alone needs two distinct blocks within one road width (loc_rule "
            "two_blocks). The paper's whole method: At intersections, Two blocks only and the Line "
            "scan orientation. The rule used is recorded in run_info (location_rule).",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterEnum(
                "ORIENTATION",
                self.tr("Orientation method"),
                options=[self.tr("Default"), self.tr("Line scan only (the paper)")],
                defaultValue=0,
            ),
            "How each kept detection's walking and stripe bearings are measured (the command line's "
            "--orientation default or linescan): the library's best estimator, or the paper's rotating "
            "line scan without refinements (as in 'Estimate crossing orientation'). Recorded in "
            "run_info (orientation_method).",
            advanced=True,
        )
        self.add_network_parameter()
        self.add(
            QgsProcessingParameterNumber(
                "SCORE_THRESHOLD",
                self.tr("Detector score threshold"),
                type=QgsProcessingParameterNumber.Double,
                optional=True,
                **library_range("SCORE_THRESHOLD"),
            ),
            "Minimum detector confidence for a footprint to be kept (above 0, at most 1, as the "
            "command line's --score-threshold). Leave empty for the model's own calibrated threshold.",
        )
        self.add(
            QgsProcessingParameterNumber(
                "CLS_THRESHOLD",
                self.tr("Classifier probability threshold"),
                type=QgsProcessingParameterNumber.Double,
                optional=True,
                **library_range("CLS_THRESHOLD"),
            ),
            "A detection is classifier-valid (cls_valid) when the classifier's probability that it "
            "is a zebra crossing is at least this. Leave empty for the classifier's own threshold "
            "(0.5 for the shipped one).",
        )
        self.add(
            QgsProcessingParameterExtent("BBOX", self.tr("Area of interest"), optional=True),
            "Optional area of interest (any CRS; converted to WGS84; typed as text it is xmin,xmax,ymin,ymax). "
            "Only crossings inside it are kept; the OSM data within the OSM margin of it builds the "
            "road model. Leave empty for the orthophoto's area.",
        )
        self.add(
            QgsProcessingParameterNumber(
                "OSM_MARGIN",
                self.tr("OSM margin around the orthophoto or extent (m)"),
                type=QgsProcessingParameterNumber.Double,
                **library_range("OSM_MARGIN_M", default=300.0),
            ),
            "Only the OSM data within this distance of the area of interest (without one, of the "
            "orthophoto) builds the street graph and the city blocks (fast on city extracts; blocks "
            "cut by the edge are closed there). Without an area of interest it is not used for XYZ "
            "imagery covering the whole world.",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterBoolean(
                "OSM_WHOLE_FILE", self.tr("Use the whole OSM file (ignore the OSM margin)"), defaultValue=False
            ),
            "Build the street graph and blocks from every way of the OSM file, however far from the "
            "area of interest (slower on city extracts; --osm-margin all of the command line).",
            advanced=True,
        )
        self.add_overpass_parameters(grown_by_margin=True)
        for name, label, command in (
            ("DETECTOR", "Detector model (ONNX)", "train-detector"),
            ("CLASSIFIER", "Classifier model (ONNX)", "train-classifier"),
        ):
            self.add(
                QgsProcessingParameterFile(
                    name,
                    self.tr(label),
                    behavior=QgsProcessingParameterFile.File,
                    fileFilter="ONNX models (*.onnx)",
                    optional=True,
                ),
                f"Leave empty for the model shipped with zebra_gis; or a model written by "
                f"'zebra-gis {command}'. Its metadata set its resolution and thresholds; the "
                "run_info table records the file used.",
                advanced=True,
            )
        self.add(
            QgsProcessingParameterNumber(
                "THREADS", self.tr("CPU threads for the models"), type=QgsProcessingParameterNumber.Integer,
                **library_range("THREADS", default=2),
            ),
            "onnxruntime threads of the detector and classifier (the command line's --threads).",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterString("ATTRIBUTION", self.tr("Imagery attribution"), optional=True),
            "The imagery's copyright line, written into run_info and the layers' descriptions (default: "
            "an XYZ layer's metadata rights, a GeoTIFF's copyright tag, a tile folder's attribution.txt).",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterFileDestination(
                "OUTPUT", self.tr("Output GeoPackage"), fileFilter=GPKG_FILE_FILTER
            ),
            "GeoPackage to write (replaced if it exists) with all result layers and their styles.",
        )
        self.addOutput(QgsProcessingOutputMultipleLayers("OUTPUT_LAYERS", self.tr("Result layers")))
        self.add_layer_outputs(LAYERS)
        self.addOutput(QgsProcessingOutputNumber("N_CROSSINGS", self.tr("Number of detections")))
        self.addOutput(
            QgsProcessingOutputNumber("N_VERIFIED", self.tr("Number of verified crossings"))
        )

    def run_library(self, parameters, context, feedback, progress):
        from zebra_gis.pipeline import detect_crossings, write_result

        # a tile folder typed relative to the working folder is recorded by its absolute path
        xyz = absolute_file_path((self.parameterAsString(parameters, "XYZ_URL", context) or "").strip())
        layer = None if xyz else self.parameterAsRasterLayer(parameters, "IMAGERY", context)
        imagery = xyz or imagery_from_layer(layer, feedback)
        xyz_options = xyz_layer_options(layer)
        attribution = (self.parameterAsString(parameters, "ATTRIBUTION", context) or "").strip() or None
        if not imagery:
            raise QgsProcessingException(
                "Give an orthophoto raster layer or an XYZ tile URL template."
            )
        mode = MODES[self.parameterAsEnum(parameters, "MODE", context)]
        location_rule = LOCATION_RULES[self.parameterAsEnum(parameters, "LOCATION_RULE", context)]
        orientation_method = METHODS[self.parameterAsEnum(parameters, "ORIENTATION", context)]
        score = optional_number(self, parameters, "SCORE_THRESHOLD", context)
        cls_threshold = optional_number(self, parameters, "CLS_THRESHOLD", context)
        bbox = extent_bbox_wgs84(self, parameters, "BBOX", context)
        osm_margin = (None if self.parameterAsBoolean(parameters, "OSM_WHOLE_FILE", context)
                      else self.parameterAsDouble(parameters, "OSM_MARGIN", context))
        output = self.parameterAsFileOutput(parameters, "OUTPUT", context)
        models = {
            key: self.parameterAsFile(parameters, name, context) or None
            for key, name in (("detector", "DETECTOR"), ("classifier", "CLASSIFIER"))
        }
        check_gpkg_output(output, [("the OpenStreetMap input", self.parameterAsFile(parameters, "OSM", context)),
                                   ("the imagery", imagery),
                                   ("the detector model", models["detector"]),
                                   ("the classifier model", models["classifier"])])
        osm_path = self.osm_input(parameters, context, feedback, bbox, margin_m=osm_margin or 0.0, imagery=imagery)

        with imagery_source(imagery, **xyz_options) as source:
            result = detect_crossings(
                osm=osm_path,
                imagery=source,
                mode=mode,
                location_rule=location_rule,
                orientation_method=orientation_method,
                network=self.network(parameters, context),
                threads=self.parameterAsInt(parameters, "THREADS", context),
                attribution=attribution or xyz_options.get("attribution"),
                bbox=bbox,
                osm_margin_m=osm_margin,
                score_threshold=score,
                cls_threshold=cls_threshold,
                progress=progress,
                **models,
            )
        self.check_cancelled(feedback)
        feedback.pushInfo(result.summary())
        write_result(result, output, overwrite=True)
        names = list(LAYERS)  # zebra_gis.pipeline.LAYER_ORDER (a test keeps them equal)
        uris = load_on_completion(context, output, names, "OUTPUT")
        crossings = result.layers["crossings"]
        n_verified = int(crossings["verified"].sum()) if len(crossings) else 0
        return {
            "OUTPUT": output,
            "OUTPUT_LAYERS": uris,
            **self.layer_results(LAYERS, uris),
            "N_CROSSINGS": len(crossings),
            "N_VERIFIED": n_verified,
        }
