"""zebra_crossings:roads — intersections, city blocks and OSM crossings from an OSM file."""

from qgis.core import (
    QgsProcessingOutputMultipleLayers,
    QgsProcessingOutputNumber,
    QgsProcessingParameterExtent,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
)

from ..qgis_io import check_gpkg_output, extent_bbox_wgs84, load_on_completion
from .base import BBOX_HELP, GPKG_FILE_FILTER, ZebraAlgorithm, library_range

#: The road model's layers and their geometry kinds (one vector-layer output each).
LAYERS = {"roads": "line", "intersections": "point", "blocks": "polygon", "osm_crossings": "point"}


class RoadModelAlgorithm(ZebraAlgorithm):
    NAME = "roads"
    STAGES = 2  # reading the OSM file, the blocks
    DISPLAY = "Extract intersections and city blocks"
    HELP = (
        "Builds the road model of an OpenStreetMap extract: the drivable street network, its "
        "intersections (nodes where three or more streets meet, with nearby nodes merged within "
        "the tolerance), the city blocks (faces of the street network minus the carriageway) and "
        "the crossings already mapped in OSM.<br><br>"
        "Output: one GeoPackage with the layers <b>roads</b> (street segments with their "
        "estimated width <i>width_m</i> and bearing), <b>intersections</b> (points with the "
        "number of streets), <b>blocks</b> (polygons with <i>block_id</i>) and "
        "<b>osm_crossings</b>, all in the local UTM zone, each loaded with its QGIS style.<br>"
        "These layers are what 'Detect zebra crossings' uses to choose where to look and what "
        "'Verify crossings against city blocks' checks detections against."
    )

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.add_osm_parameter("OSM", optional=True)
        self.add(
            QgsProcessingParameterExtent("BBOX", self.tr("Area of interest"), optional=True),
            BBOX_HELP,
        )
        self.add_overpass_parameters()
        self.add(
            QgsProcessingParameterNumber(
                "TOLERANCE",
                self.tr("Intersection merge tolerance (m)"),
                type=QgsProcessingParameterNumber.Double,
                **library_range("TOLERANCE_M", default=10.0),
            ),
            "Street nodes closer than this (metres) are merged into one intersection, so that a "
            "dual carriageway crossing gives one intersection rather than four.",
        )
        self.add_network_parameter()
        self.add(
            QgsProcessingParameterFileDestination(
                "OUTPUT", self.tr("Output GeoPackage"), fileFilter=GPKG_FILE_FILTER
            ),
            "GeoPackage to write (replaced if it exists) with the layers roads, intersections, "
            "blocks and osm_crossings and a run_info table recording the inputs and versions.",
        )
        self.addOutput(
            QgsProcessingOutputMultipleLayers("OUTPUT_LAYERS", self.tr("Road model layers"))
        )
        self.add_layer_outputs(LAYERS)
        for name in LAYERS:
            self.addOutput(
                QgsProcessingOutputNumber(f"N_{name.upper()}", self.tr(f"Number of {name}"))
            )

    def run_library(self, parameters, context, feedback, progress):
        from zebra_gis.export.gpkg import collect_run_info, layer_descriptions, write_geopackage
        from zebra_gis.roads import road_model_from_file

        bbox = extent_bbox_wgs84(self, parameters, "BBOX", context)
        tolerance = self.parameterAsDouble(parameters, "TOLERANCE", context)
        output = self.parameterAsFileOutput(parameters, "OUTPUT", context)
        check_gpkg_output(output, [("the OpenStreetMap input", self.parameterAsFile(parameters, "OSM", context))])
        osm_path = self.osm_input(parameters, context, feedback, bbox)

        network = self.network(parameters, context)
        model = road_model_from_file(osm_path, bbox=bbox, tolerance_m=tolerance, network=network, progress=progress)
        layers = {name: getattr(model, name) for name in LAYERS}
        self.check_cancelled(feedback)
        feedback.pushInfo(
            ", ".join(f"{len(gdf)} {name}" for name, gdf in layers.items())
            + f" (CRS {model.crs.to_string()})"
        )
        run_info = collect_run_info(
            tool="qgis:zebra_crossings:roads", osm=osm_path, bbox=bbox, tolerance_m=tolerance, network=network,
            **{f"road_model.{k}": v for k, v in model.stats.items()},
        )
        write_geopackage(output, layers, run_info=run_info, overwrite=True, descriptions=layer_descriptions(layers))
        uris = load_on_completion(context, output, list(LAYERS), "OUTPUT")
        results = {"OUTPUT": output, "OUTPUT_LAYERS": uris, **self.layer_results(LAYERS, uris)}
        for name, gdf in layers.items():
            results[f"N_{name.upper()}"] = len(gdf)
        return results
