"""zebra_crossings:orientation — walking bearing and stripe geometry of given crossings."""

import math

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

#: The finest chip GSD read from a tile service (m/px): the floor zebra_gis.pipeline puts on a raster's
#: native resolution.
FINEST_READ_GSD_M = 0.05


def read_gsd(source, crossings):
    """The chip GSD to read ``source`` at for ``crossings``: for a tile service, its finest zoom's
    resolution at their latitude when finer than the library's default (0.1 m), down to
    :data:`FINEST_READ_GSD_M`; ``None`` (the library's default) for any other source. (*detect* and
    ``zebra-gis detect`` read tile chips at the detector's 0.1 m: a tile source reports no native
    resolution to the pipeline.)

    At 0.1 m from zoom-20 tiles (0.098 m at 49°N) every chip was resampled a second time, on top
    of the tiles' own resampling: on the test crossing the stripe counter found one stripe where
    it finds eight at the tiles' own resolution (the bearing stayed within 1°). Over 18 such
    crossings the count of a point is no more often right at one resolution than at the other
    (its 24 m window was what failed it: docs/qgis.md).
    """
    finest = getattr(source, "finest_gsd_m", None)
    if not callable(finest) or not len(crossings):
        return None
    import inspect

    from zebra_gis.orientation import orient_crossings

    default = float(inspect.signature(orient_crossings).parameters["gsd"].default)
    _w, s, _e, n = crossings.geometry.to_crs(4326).total_bounds
    lat = 0.5 * (float(s) + float(n))
    if not math.isfinite(lat):  # (no geometry at all)
        return None
    return min(default, max(float(finest(lat)), FINEST_READ_GSD_M))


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
        "<i>crossing_length_m</i>, <i>crossing_width_m</i> and, for polygons, "
        "<i>footprint_diff_deg</i> (the angle between the walking direction and the polygon's "
        "nearer axis, 0-45 degrees: above 5 with band_measured false the walking direction is "
        "likely off; empty for points). Crossings outside the imagery get "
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

        # an XYZ layer's own settings (zmax, 512-px tiles, its referer), as in detect, and its tiles
        # read at their own resolution (read_gsd)
        with imagery_source(imagery, **xyz_layer_options(imagery_layer)) as source:
            gsd = read_gsd(source, crossings)
            oriented = orient_crossings(
                crossings, source, roads=roads, method=method, progress=progress,
                **({} if gsd is None else {"gsd": gsd}),
            )
        self.check_cancelled(feedback)
        n_ok = int(oriented["crossing_bearing_deg"].notna().sum()) if len(oriented) else 0
        feedback.pushInfo(f"{n_ok} of {len(oriented)} crossings oriented")
        run_info = collect_run_info(
            tool="qgis:zebra_crossings:orientation", imagery=imagery, method=method,
            **({} if gsd is None else {"gsd_m": gsd}),
        )
        from zebra_gis.export.gpkg import imagery_label

        return {"OUTPUT": write_crossing_layer(
            context, output, path, layer, oriented, run_info,
            f"Crossings with their orientation measured by zebra_gis ({method}) in {imagery_label(imagery)}.")}
