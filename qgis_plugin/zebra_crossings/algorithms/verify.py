"""zebra_crossings:verify — location-wise verification of crossings against city blocks."""

from qgis.core import (
    QgsProcessing,
    QgsProcessingException,
    QgsProcessingOutputNumber,
    QgsProcessingParameterEnum,
    QgsProcessingParameterExtent,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterNumber,
    QgsProcessingParameterVectorDestination,
)

from ..qgis_io import (
    crossing_layer_output,
    extent_bbox_wgs84,
    source_to_gdf,
    write_crossing_layer,
)
from .base import ZebraAlgorithm

#: The library's ``rule`` values of the RULE choices.
RULES = ("sides", "paper")

#: Margin (m) around the crossings when reading only part of an OSM file (the detection's default).
OSM_MARGIN_M = 300.0


class VerifyCrossingsAlgorithm(ZebraAlgorithm):
    NAME = "verify"
    DISPLAY = "Verify crossings against city blocks"
    HELP = (
        "Location-wise verification (the paper's Algorithm 1): a real crossing lies on the "
        "street, and within one road width of at least two distinct city blocks (the kerbs it "
        "connects). By default (Rule) a crossing with fewer blocks near is also accepted when one "
        "block lies on both sides of the street (a dead end, a street leaving the data) or when the "
        "walk across the street reaches a block on each side over carriageway only (a dual "
        "carriageway, a large junction); <i>loc_rule</i> says which rule accepted it "
        "(<i>two_blocks</i> is Algorithm 1).<br><br>"
        "Give either the OpenStreetMap file of the area (the road model is built from it, only "
        "around the crossings) or the <b>blocks</b> and <b>roads</b> layers of 'Extract "
        "intersections and city blocks'.<br>"
        "Output: the crossings with <i>loc_valid</i> (passes the test), <i>loc_rule</i> (the rule "
        "that accepted it: <i>two_blocks</i>, <i>both_sides</i>, <i>across_carriageways</i>, or "
        "<i>data_edge</i> for a street along the edge of the OSM data, whose far kerb lies beyond "
        "it: known from the OSM file only, not from layers), <i>on_street</i>, "
        "<i>n_blocks_near</i>, <i>block_a</i> / <i>block_b</i> (the blocks on either side, -1 "
        "when none or beyond the data), <i>road_edge_id</i>, <i>osm_way_id</i> and <i>road_name</i> "
        "(the OSM way the crossing lies on and its name, as in 'Detect zebra crossings': a street "
        "segment may join ways of several names; -1 / empty for roads layers without OSM ways), "
        "<i>road_width_m</i>, <i>road_width_source</i>, <i>road_bearing_deg</i>, "
        "<i>dist_to_road_m</i> and <i>search_radius_m</i>."
    )

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.add(
            QgsProcessingParameterFeatureSource(
                "INPUT",
                self.tr("Crossings"),
                types=[QgsProcessing.TypeVectorPoint, QgsProcessing.TypeVectorPolygon],
            ),
            "Crossing points or footprints in any CRS (detections, OSM crossings, your own mapping). "
            "Polygons are tested at their centroid. A crossing_bearing_deg field, when present, "
            "picks the block on each side of the street.",
        )
        self.add_osm_parameter("OSM", optional=True)
        self.add(
            QgsProcessingParameterFeatureSource(
                "BLOCKS",
                self.tr("City blocks"),
                types=[QgsProcessing.TypeVectorPolygon],
                optional=True,
            ),
            "Instead of the OSM file: city block polygons with a block_id field, in a metric CRS "
            "(the blocks layer of 'Extract intersections and city blocks').",
        )
        self.add(
            QgsProcessingParameterFeatureSource(
                "ROADS", self.tr("Roads"), types=[QgsProcessing.TypeVectorLine], optional=True
            ),
            "Instead of the OSM file: road centre lines with width_m, in the blocks' CRS (the roads "
            "layer of 'Extract intersections and city blocks').",
        )
        self.add(
            QgsProcessingParameterExtent(
                "BBOX", self.tr("Area of the OSM file to read"), optional=True
            ),
            "Optional part of the OSM file to read (any CRS; converted to WGS84): only roads "
            "touching it are used. Leave empty for the crossings' extent plus about 300 m.",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterNumber(
                "WIDTH_FACTOR",
                self.tr("Search radius (× road width)"),
                type=QgsProcessingParameterNumber.Double,
                defaultValue=1.0,
                minValue=0.1,
                maxValue=10.0,
            ),
            "Blocks are counted within this multiple of the nearest road's width (the paper: 1).",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterNumber(
                "MIN_RADIUS",
                self.tr("Minimum search radius (m)"),
                type=QgsProcessingParameterNumber.Double,
                defaultValue=4.0,
                minValue=0.0,
                maxValue=100.0,
            ),
            "Lower bound of the search radius, for narrow or untagged streets.",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterNumber(
                "MIN_BLOCKS",
                self.tr("Blocks required"),
                type=QgsProcessingParameterNumber.Integer,
                defaultValue=2,
                minValue=1,
                maxValue=10,
            ),
            "Distinct blocks that must be near a valid crossing (the paper: 2).",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterEnum(
                "RULE",
                self.tr("Rule"),
                options=[self.tr("Two blocks, or one block on both sides, or across the carriageways (or to the "
                                 "edge of the OSM data)"),
                         self.tr("Two blocks only (the paper's Algorithm 1)")],
                defaultValue=0,
            ),
            "Which crossings are location-valid: the library's default also accepts a crossing near one "
            "block lying on both sides of the street, or whose walk across the street reaches a block on "
            "each side over carriageway only (loc_rule both_sides, across_carriageways), or a block on one "
            "side and the edge of the OSM file's data on the other (data_edge); the paper's "
            "Algorithm 1 alone needs the blocks required (loc_rule two_blocks).",
            advanced=True,
        )
        self.add_network_parameter(
            note="With the OpenStreetMap file: choose the Streets 'Detect zebra crossings' or 'Extract "
                 "intersections and city blocks' ran with, for the same road model (the City blocks and "
                 "Roads layers carry their own).")
        self.add(
            QgsProcessingParameterVectorDestination("OUTPUT", self.tr("Verified crossings")),
            "GeoPackage layer to write (named 'crossings' unless a layer name is given).",
        )
        self.addOutput(QgsProcessingOutputNumber("N_CROSSINGS", self.tr("Number of crossings")))
        self.addOutput(
            QgsProcessingOutputNumber("N_VALID", self.tr("Number of location-valid crossings"))
        )

    def stages(self, parameters):
        """The road model's two stages (an OSM file, no layers) and the verification."""
        layers = parameters.get("BLOCKS") not in (None, "") and parameters.get("ROADS") not in (None, "")
        return 3 if parameters.get("OSM") and not layers else 1

    def run_library(self, parameters, context, feedback, progress):
        from zebra_gis.export.gpkg import collect_run_info
        from zebra_gis.verify import verify_location

        osm_path = self.parameterAsFile(parameters, "OSM", context) if parameters.get("OSM") else ""
        # before any work; the layer goes into the GeoPackage beside its other layers
        output, path, layer = crossing_layer_output(
            self, parameters, context, [("the OpenStreetMap input", osm_path)],
            [("input crossings", "INPUT"), ("city blocks", "BLOCKS"), ("roads", "ROADS")])
        crossings = source_to_gdf(
            self.parameterAsSource(parameters, "INPUT", context),
            context,
            feedback,
            name="crossings",
            param="INPUT",
        )
        blocks_source = self.parameterAsSource(parameters, "BLOCKS", context)
        roads_source = self.parameterAsSource(parameters, "ROADS", context)
        rule = RULES[self.parameterAsEnum(parameters, "RULE", context)]
        network = None  # (the OSM file's road model only)

        if blocks_source is not None and roads_source is not None:
            if osm_path:
                feedback.pushWarning("Both the OpenStreetMap file (OSM) and the City blocks and Roads layers "
                                     "(BLOCKS, ROADS) were given: the layers are used, the OSM file is not read.")
            blocks = source_to_gdf(blocks_source, context, feedback, name="blocks", param="BLOCKS")
            roads = source_to_gdf(roads_source, context, feedback, name="roads", param="ROADS")
            blocks = _metric(blocks, feedback)
            if roads.crs is not None and blocks.crs is not None and roads.crs != blocks.crs:
                roads = roads.to_crs(blocks.crs)  # (the library would warn about a CRS the user did not choose)
            extent = None  # layers say nothing of where the data ends
            source = "layers"
        elif osm_path:
            if blocks_source is not None or roads_source is not None:
                given, missing = (("City blocks (BLOCKS)", "Roads (ROADS)") if blocks_source is not None
                                  else ("Roads (ROADS)", "City blocks (BLOCKS)"))
                feedback.pushWarning(f"{given} given without {missing}: not used; the road model is built from "
                                     "the OpenStreetMap file (OSM). Give both layers to verify against them.")
            from zebra_gis.errors import EmptyAreaError
            from zebra_gis.roads import road_model_from_file

            given = extent_bbox_wgs84(self, parameters, "BBOX", context)
            bbox = given or _around(crossings)
            network = self.network(parameters, context)
            try:
                model = road_model_from_file(osm_path, bbox=bbox, network=network, progress=progress)
            except EmptyAreaError as exc:
                if given is not None or bbox is None:
                    raise
                raise _no_streets_around_the_crossings(exc, osm_path, bbox) from None
            blocks, roads = model.blocks, model.roads
            extent = model.data_extent_polygon()  # the edge of the data (loc_rule data_edge)
            source = osm_path
        else:
            raise QgsProcessingException(
                "Give the OpenStreetMap file, or both the City blocks and the Roads layers."
            )
        self.check_cancelled(feedback)
        # in the blocks' metric CRS, the result back in the crossings' own (the library would warn
        # on every run about a reprojection the plugin chose: detect's layers are in EPSG:4326)
        own_crs = crossings.crs
        work = (crossings.to_crs(blocks.crs) if own_crs is not None and blocks.crs is not None
                and own_crs != blocks.crs else crossings)
        verified = verify_location(
            work,
            blocks=blocks,
            roads=roads,
            width_factor=self.parameterAsDouble(parameters, "WIDTH_FACTOR", context),
            min_radius_m=self.parameterAsDouble(parameters, "MIN_RADIUS", context),
            min_blocks=self.parameterAsInt(parameters, "MIN_BLOCKS", context),
            extent=extent,
            rule=rule,
            progress=progress,
        )
        if work is not crossings:
            verified = verified.to_crs(own_crs)
        n_valid = int(verified["loc_valid"].sum()) if len(verified) else 0
        feedback.pushInfo(f"{n_valid} of {len(verified)} crossings are location-valid")
        run_info = collect_run_info(tool="qgis:zebra_crossings:verify", road_model=source,
                                    rule=rule, **({"network": network} if network else {}))
        from zebra_gis.export.gpkg import OSM_ATTRIBUTION

        uri = write_crossing_layer(
            context, output, path, layer, verified, run_info,
            f"Crossings checked by zebra_gis's location rule (on a street, near two city blocks). Street data "
            f"{OSM_ATTRIBUTION}.",
        )
        return {"OUTPUT": uri, "N_VALID": n_valid, "N_CROSSINGS": len(verified)}


def _metric(blocks, feedback):
    """The blocks in a metric CRS, as the library needs them: a layer in degrees (a detect output
    in EPSG:4326, say) or another CRS without ground metres is reprojected to its UTM zone (the
    library then brings the roads and crossings to it)."""
    from zebra_gis.geo import metric_crs_for

    if blocks.crs is None or not len(blocks):
        return blocks
    crs = metric_crs_for(blocks)
    if crs == blocks.crs:
        return blocks
    feedback.pushInfo(f"The blocks are in {blocks.crs.name}; verifying in {crs.name}.")
    return blocks.to_crs(crs)


def _no_streets_around_the_crossings(exc, osm_path, bbox):
    """The library's "bbox ... lies outside the data" (or "holds no OSM data of") for the area the
    plugin chose around the crossings (no BBOX given): said of the crossings, with the fix. Other
    empty-area errors (no streets there, a file without nodes) keep the library's words, with the
    area they are about."""
    import os

    from zebra_gis.errors import EmptyAreaError

    area = f"the crossings (INPUT) and {OSM_MARGIN_M:g} m around them ({','.join(f'{v:.5f}' for v in bbox)})"
    bounds = getattr(exc, "data_bounds", None)
    if bounds is None:
        return EmptyAreaError(f"reading {os.path.basename(osm_path)} for {area}: {exc}")
    w, s, e, n = bbox
    bw, bs, be, bn = bounds
    where = "hold no OSM data of" if (w <= be and e >= bw and s <= bn and n >= bs) else "lie outside the data of"
    return EmptyAreaError(
        f"{area} {where} {os.path.basename(osm_path)} (which covers {','.join(f'{v:.5f}' for v in bounds)}); "
        "give the OpenStreetMap file of the crossings' area, or the City blocks and Roads layers (BLOCKS, ROADS)")


def _around(crossings):
    """WGS84 bbox of the crossings grown by :data:`OSM_MARGIN_M` metres (``None`` for an empty layer)."""
    if len(crossings) == 0 or crossings.crs is None:
        return None
    from zebra_gis.geo import bbox_buffered_m

    w, s, e, n = crossings.to_crs("EPSG:4326").total_bounds
    return bbox_buffered_m((float(w), float(s), float(e), float(n)), OSM_MARGIN_M)
