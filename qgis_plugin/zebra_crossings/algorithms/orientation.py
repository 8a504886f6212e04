"""zebra_crossings:orientation — walking bearing and stripe geometry of given crossings."""

from qgis.core import (
    QgsProcessing,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterVectorDestination,
)

from ..qgis_io import (
    crossing_layer_output,
    imagery_from_layer,
    imagery_source,
    source_to_gdf,
    write_crossing_layer,
    xyz_layer_options,
)
from .base import ZebraAlgorithm

METHODS = ("default", "linescan")


class OrientationAlgorithm(ZebraAlgorithm):
    NAME = "orientation"
    DISPLAY = "Estimate crossing orientation"
    HELP = (
        "Estimates the orientation of known zebra crossings from the orthophoto: the image "
        "around each crossing is binarised (K-means) and a rotating line scan finds the stripe "
        "direction and period.<br><br>"
        "Input: crossing points or footprint polygons (any CRS), e.g. OSM crossings, your own "
        "mapping or the output of 'Detect zebra crossings'. For polygons only the pixels inside "
        "the footprint are used.<br>"
        "Output: the same features with <i>crossing_bearing_deg</i> (walking direction, degrees "
        "clockwise from true north in [0, 180)), <i>stripe_bearing_deg</i>, "
        "<i>road_bearing_deg</i> and <i>skew_deg</i> (when a road layer is given), "
        "<i>band_measured</i> (false: the walking direction could not be checked against the "
        "painted band and is taken perpendicular to the stripes), "
        "<i>orientation_confidence</i>, <i>stripe_count</i>, <i>stripe_period_m</i>, "
        "<i>crossing_length_m</i>, <i>crossing_width_m</i>. Crossings outside the imagery get "
        "empty (NaN) values."
    )

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.add(
            QgsProcessingParameterFeatureSource(
                "INPUT",
                self.tr("Crossings"),
                types=[QgsProcessing.TypeVectorPoint, QgsProcessing.TypeVectorPolygon],
            ),
            "Crossing points or footprint polygons. Only selected features are used when "
            "'Selected features only' is ticked.",
        )
        self.add(
            QgsProcessingParameterRasterLayer("IMAGERY", self.tr("Orthophoto")),
            "Georeferenced aerial image (GeoTIFF/COG) covering the crossings, about 10 cm/px, or an XYZ "
            "tile layer (its maximum zoom, 512-px tiles and referer are used, as in 'Detect zebra crossings').",
        )
        self.add(
            QgsProcessingParameterFeatureSource(
                "ROADS",
                self.tr("Roads (optional)"),
                types=[QgsProcessing.TypeVectorLine],
                optional=True,
            ),
            "Road centre lines (e.g. the roads layer of 'Extract intersections and city blocks'); "
            "with them each crossing also gets road_bearing_deg and skew_deg.",
        )
        self.add(
            QgsProcessingParameterEnum(
                "METHOD",
                self.tr("Method"),
                options=[self.tr("Default"), self.tr("Line scan only")],
                defaultValue=0,
            ),
            "Default: the library's best estimator. Line scan only: the paper's rotating line scan "
            "without refinements.",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterVectorDestination("OUTPUT", self.tr("Oriented crossings")),
            "GeoPackage layer to write (named 'crossings' unless a layer name is given).",
        )

    def run_library(self, parameters, context, feedback, progress):
        from zebra_gis.export.gpkg import collect_run_info
        from zebra_gis.orientation import orient_crossings

        imagery_layer = self.parameterAsRasterLayer(parameters, "IMAGERY", context)
        imagery = imagery_from_layer(imagery_layer, feedback)
        # before any work; the layer goes into the GeoPackage beside its other layers
        output, path, layer = crossing_layer_output(
            self, parameters, context, [("the imagery", imagery)],
            [("input crossings", "INPUT"), ("roads", "ROADS")])
        crossings = source_to_gdf(
            self.parameterAsSource(parameters, "INPUT", context),
            context,
            feedback,
            name="crossings",
            param="INPUT",
        )
        roads_source = self.parameterAsSource(parameters, "ROADS", context)
        roads = (
            source_to_gdf(roads_source, context, feedback, name="roads", param="ROADS")
            if roads_source is not None
            else None
        )
        method = METHODS[self.parameterAsEnum(parameters, "METHOD", context)]

        # an XYZ layer's own settings (zmax, 512-px tiles, its referer), as in detect
        with imagery_source(imagery, **xyz_layer_options(imagery_layer)) as source:
            oriented = orient_crossings(
                crossings, source, roads=roads, method=method, progress=progress
            )
        self.check_cancelled(feedback)
        n_ok = int(oriented["crossing_bearing_deg"].notna().sum()) if len(oriented) else 0
        feedback.pushInfo(f"{n_ok} of {len(oriented)} crossings oriented")
        run_info = collect_run_info(
            tool="qgis:zebra_crossings:orientation", imagery=imagery, method=method
        )
        from zebra_gis.export.gpkg import imagery_label

        return {"OUTPUT": write_crossing_layer(
            context, output, path, layer, oriented, run_info,
            f"Crossings with their orientation measured by zebra_gis ({method}) in {imagery_label(imagery)}.")}
