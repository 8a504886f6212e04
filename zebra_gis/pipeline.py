"""The end-to-end job: OSM + imagery → verified, oriented crossings as GeoPackage layers.

Stages (each usable alone from its own module)::

    road model (roads, intersections, blocks, OSM crossings)      zebra_gis.roads
      → chips (intersections | corridors)                          zebra_gis.chips
      → detector on each chip, footprints in world coordinates     zebra_gis.detect
      → classifier probability on each detection                   zebra_gis.detect
      → duplicates across overlapping chips merged (polygon NMS)
      → orientation of each kept detection, in its chip's pixels    zebra_gis.orientation
      → location-wise verification (Algorithm 1) + decision        zebra_gis.verify
      → conflation with OSM crossings                              zebra_gis.conflate
      → block-to-block links                                       zebra_gis.links

Chips are read and processed one at a time, so memory does not grow with the chips; only the
detections are kept, each with the grey window around its footprint that orientation measures
(10 kB on average at 0.1 m/px) until the merge has dropped the duplicates (45 % of them on the
sample).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import geopandas as gpd
import numpy as np
import pandas as pd
import pyproj
import shapely
from shapely.geometry import Polygon

from zebra_gis import ranges
from zebra_gis.chips import corridor_chips, intersection_chips
from zebra_gis.conflate import conflate_with_osm, crossing_control, mark_not_imaged
from zebra_gis.errors import (
    CRSError,
    EmptyAreaError,
    ImageryError,
    InputTypeError,
    NoGeoreferenceError,
    OptionError,
    check_number,
    check_path,
    exception_summary,
)
from zebra_gis.export.gpkg import OSM_ATTRIBUTION
from zebra_gis.geo import bbox_buffered_m, is_duplicate
from zebra_gis.links import links_from_crossings
from zebra_gis.orientation import (
    ORIENTATION_COLUMNS,
    _footprint_diff_deg,
    image_angle_to_bearing,
    orient_window,
    orientation_window,
    skew_to_road_deg,
)
from zebra_gis.orientation import check_method as check_orientation_method
from zebra_gis.progress import ProgressCallback, check_progress, report
from zebra_gis.roads import (
    RoadModel,
    osm_crossing_geometry_types,
    output_crs,
    road_model_from_file,
)
from zebra_gis.verify import (
    check_location_rule,
    check_rule,
    classifier_decision,
    decide,
    verify_location,
)

log = logging.getLogger(__name__)

#: The imagery resolutions (m/px) the detector is measured to work at (synthetic imagery blurred
#: and resampled from 0.05 m: verified P >= 0.97, R >= 0.93 over 94 crossings at 0.05-0.25 m).
SUPPORTED_GSD_M = (0.05, 0.25)
#: Imagery coarser than this (m/px) draws a warning: recall falls (0.87 at 0.30 m, 0.57 at 0.40 m).
COARSE_IMAGERY_GSD_M = 0.275
#: ... and from this one on, hardly a crossing is found (1 of 40 at 0.50 m).
UNRESOLVED_IMAGERY_GSD_M = 0.45


def coarse_imagery_warning(gsd: float, *, what: str = "imagery") -> str | None:
    """The warning for ``what`` at ``gsd`` m/px when it is coarser than :data:`SUPPORTED_GSD_M`
    (None when it is not), graded by how much of the detector's recall is lost."""
    if not gsd > COARSE_IMAGERY_GSD_M:
        return None
    lo, hi = SUPPORTED_GSD_M
    fix = f"use imagery of {lo:g}-{hi:g} m (aerial orthophotos, XYZ zoom 19-20)"
    if gsd >= UNRESOLVED_IMAGERY_GSD_M:
        return (f"the {what} has {gsd:.2f} m per pixel: zebra stripes (0.4-0.5 m wide) are not resolved, so few or "
                f"no crossings will be found (1 of 40 at 0.50 m on synthetic imagery); {fix}")
    return (f"the {what} has {gsd:.2f} m per pixel, coarser than the {hi:g} m the detector is measured to work at: "
            "crossings will be missed (verified recall on synthetic imagery 0.93 at 0.10-0.25 m, 0.87 at 0.30 m, "
            f"0.73 at 0.35 m, 0.57 at 0.40 m; real satellite imagery does worse); {fix}")

__all__ = ["DetectionResult", "detect_crossings", "write_result", "LAYER_ORDER", "CROSSING_COLUMNS"]

#: The layers of a detection GeoPackage, in writing order.
LAYER_ORDER = (
    "crossings",
    "crossing_footprints",
    "crossing_links",
    "intersections",
    "blocks",
    "roads",
    "chips",
    "osm_crossings",
)

#: Attribute columns of the ``crossings`` layer (besides the geometry), in order.
CROSSING_COLUMNS = (
    "crossing_id",
    *ORIENTATION_COLUMNS,  # (its last, footprint_diff_deg: the walking bearing against the detector box)
    "score",
    "cls_score",
    "cls_valid",
    "loc_valid",
    "loc_rule",
    "on_street",
    "block_a",
    "block_b",
    "n_blocks_near",
    "road_edge_id",
    "osm_way_id",
    "road_name",
    "road_width_m",
    "road_width_source",
    "dist_to_road_m",
    "status",
    "verified",
    "intersection_id",
    "traffic_signals",
    "osm_status",
    "osm_match_id",
    "osm_match_type",
    "osm_crossing",
    "crossing_control",
    "dist_to_osm_m",
    "chip_id",
    "n_chips",
    "source_image",
    "model_version",
)


@dataclass(eq=False)
class DetectionResult:
    """What :func:`detect_crossings` returns.

    Attributes
    ----------
    layers : dict of str → geopandas.GeoDataFrame
        ``crossings``, ``crossing_footprints``, ``crossing_links``, ``intersections``, ``blocks``,
        ``roads``, ``chips``, ``osm_crossings`` in the output CRS.
    crs : pyproj.CRS
        The metric CRS the work was done in (local UTM).
    stats : dict
        Counts and per-stage wall times (seconds).
    run_info : dict
        Inputs and parameters, for the GeoPackage's ``run_info`` table.
    """

    layers: dict[str, gpd.GeoDataFrame]
    crs: pyproj.CRS
    stats: dict[str, Any] = field(default_factory=dict)
    run_info: dict[str, Any] = field(default_factory=dict)

    @property
    def crossings(self) -> gpd.GeoDataFrame:
        """The ``crossings`` layer (points)."""
        return self.layers["crossings"]

    def summary(self) -> str:
        """A short human-readable summary."""
        c = self.layers["crossings"]
        ver = int(c["verified"].sum()) if len(c) else 0
        new = int(((c["osm_status"] == "new") & c["verified"]).sum()) if len(c) else 0
        s = self.stats
        unreadable = (f", {s['chips_read_error']} unreadable: see the warnings"
                      if s.get("chips_read_error") else "")
        lost = tile_losses(self.run_info.get("imagery_stats") or {})
        return (
            f"{s.get('chips', 0)} chips ({s.get('chips_no_imagery', 0)} without imagery{unreadable}), "
            f"{len(c)} detections, {ver} verified ({new} not in OSM), "
            f"{len(self.layers['crossing_links'])} block links; "
            + (f"{lost}; " if lost else "")
            + f"{s.get('time_total_s', 0):.1f} s"
        )


def tile_losses(stats: dict[str, Any]) -> str:
    """``"17 of 44 tiles left blank (17 missing)"`` from a tile source's ``stats``; "" when none was."""
    n = int(stats.get("failures", 0) or 0)
    if not n:
        return ""
    kinds = {k: int(stats.get(k, 0) or 0) for k in ("missing", "not_image", "corrupt", "placeholder")}
    kinds["failed to download"] = n - sum(kinds.values())
    why = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in kinds.items() if v > 0)
    return f"{n} of {int(stats.get('tiles', 0) or 0)} tiles left blank ({why})"


def _nms(
    rows: list[dict],
    *,
    iou_threshold: float = 0.3,
    center_tol_m: float = 1.5,
    fragment_gap_m: float = 1.5,
    band_fill: float = 0.75,
    contain_share: float = 0.5,
) -> list[dict]:
    """Merge duplicates and pieces of one crossing.

    Duplicates (the same crossing seen in overlapping chips: IoU ≥ ``iou_threshold``, centres
    within ``center_tol_m``, or at least ``contain_share`` of the smaller one inside the other)
    are merged, keeping the most complete (farthest from a chip edge), then highest-scoring
    detection. Pieces of one crossing split by a tree, a shadow or a vehicle (within
    ``fragment_gap_m`` of each other, and together filling at least ``band_fill`` of the oriented
    rectangle around both) are joined: the kept footprint grows to that rectangle.
    """
    if not rows:
        return rows
    order = sorted(
        range(len(rows)),
        key=lambda i: (-min(rows[i]["edge_margin_m"], 3.0), -rows[i]["score"]),
    )
    polys = [rows[i]["footprint"] for i in range(len(rows))]
    tree = shapely.STRtree(polys)
    taken = np.zeros(len(rows), dtype=bool)
    keep: list[dict] = []
    for i in order:
        if taken[i]:
            continue
        taken[i] = True
        group = [i]
        fp = polys[i]
        changed = True
        while changed:  # grow until no more pieces join
            changed = False
            for j in tree.query(fp.buffer(max(center_tol_m, fragment_gap_m))):
                if taken[j]:
                    continue
                a, b = fp, polys[j]
                if is_duplicate(a, b, iou_threshold=iou_threshold, center_tol_m=center_tol_m,
                                contain_share=contain_share):
                    taken[j] = True
                    group.append(j)
                    continue
                if a.distance(b) <= fragment_gap_m:
                    union_g = a.union(b)
                    rect = union_g.minimum_rotated_rectangle
                    if rect.area > 0 and union_g.area / rect.area >= band_fill:
                        taken[j] = True
                        group.append(j)
                        fp = rect
                        changed = True
        best = dict(rows[i])
        best["footprint"] = fp
        best["n_chips"] = len({rows[k]["chip_id"] for k in group})
        best["score"] = max(rows[k]["score"] for k in group)
        best["cls_score"] = max(rows[k]["cls_score"] for k in group)
        keep.append(best)
    return keep


def detect_crossings(
    *,
    osm: str | os.PathLike | Any,
    imagery: str | os.PathLike | Any,
    mode: str = "intersections",
    bbox: Sequence[float] | None = None,
    osm_margin_m: float | None = 300.0,
    crs: Any = "EPSG:4326",
    chip_size_m: float | None = None,
    overlap_m: float = 16.0,
    score_threshold: float | None = None,
    cls_threshold: float | None = None,
    rule: str = "both",
    location_rule: str = "sides",
    orientation_method: str = "default",
    read_gsd: float | None = None,
    tolerance_m: float = 10.0,
    network: str | Callable[[Mapping[str, str]], bool] = "drive",
    detector: Any = None,
    classifier: Any = None,
    threads: int = 2,
    tta: int | None = None,
    max_chips: int | None = None,
    gdal_cache_mb: int = 64,
    attribution: str | None = None,
    progress: ProgressCallback | None = None,
) -> DetectionResult:
    """Detect, verify and orient zebra crossings.

    Parameters
    ----------
    osm : path or RoadModel
        An OSM file (``.osm``, ``.osm.bz2``, ``.osm.pbf``) or a :class:`zebra_gis.roads.RoadModel`.
    imagery : path or ImagerySource
        A georeferenced raster (GeoTIFF/COG); the tiles of an orthophoto as a folder, a glob
        pattern or a list of paths (:mod:`zebra_gis.imagery.mosaic`); an XYZ URL template; or an
        opened imagery source.
    mode : {"intersections", "corridors"}, keyword-only
        ``intersections``: one chip around each intersection (the paper). ``corridors``: chips
        covering every carriageway (also finds mid-block crossings).
    bbox : (W, S, E, N), optional
        Limit the area (degrees).
    osm_margin_m : float or None, keyword-only
        An OSM file is clipped to ``bbox`` grown by this many metres (default 300), or without
        ``bbox`` to the imagery's bounds grown by it when the imagery covers less than
        0.5° × 0.5°: a city extract and a small orthophoto build the street graph and blocks of
        the imaged area only. The clip keeps whole ways (also those passing through it between two
        nodes outside), and blocks cut by its edge are closed there (``at_data_edge``). The margin
        gives the streets on the edge of the area their blocks on both sides, which the location
        check needs; detection stays inside ``bbox`` and the imagery, while the road-model layers
        (roads, intersections, blocks) cover the clipped OSM area. ``None`` uses the whole file;
        rasters across the antimeridian always do.
    crs : CRS-like, keyword-only
        CRS of the returned layers: EPSG:4326 by default, anything
        :func:`zebra_gis.geo.map_crs` accepts (``"EPSG:2154"``, an EPSG integer, WKT, a
        ``pyproj.CRS``), or ``None`` / ``"utm"`` (also ``"metric"``, ``"model"``; any case) to
        keep the metric CRS the work is done in (the local UTM zone, ``result.crs``), as the
        command line's ``--crs utm``.
    chip_size_m : float, optional
        Chip side in metres (72 for intersections, 64 for corridors by default).
    overlap_m : float
        Corridor chip overlap in metres (16: a crossing up to 16 m across lies whole in some
        chip), at most half the chip side: corridor chips are at least 32 m by default.
    score_threshold : float, optional
        Detector score threshold. Default: the model's ``score_threshold_verified`` metadata
        with ``rule="both"`` (both verifications follow, so the detector may be more permissive;
        0.50 for models 1.4.0 to 1.6.0, 0.60 for 1.3.1 and 1.3.2, chosen on a rendered scene of a
        training city), else its ``score_threshold`` (1.6.0: 0.55). ``run_info.score_threshold``
        records the value used.
    cls_threshold : float, optional
        Classifier probability at or above which ``cls_valid`` is true (default: the
        classifier's ``score_threshold``, 0.5 for the shipped one, as in ``detect-image`` and
        ``evaluate``). ``run_info.cls_threshold`` records the value used.
    rule : {"both", "classifier", "location", "either"}
        How ``verified`` follows from the two checks (see :func:`zebra_gis.verify.decide`).
    location_rule : {"sides", "paper"}, keyword-only
        The location check's rule (:func:`zebra_gis.verify.verify_location`'s ``rule``):
        ``sides`` (default) also accepts a crossing with one block wrapping round the street (a
        dead end), blocks reached across parallel carriageways and a street along the edge of the
        data; ``paper``: the paper's Algorithm 1 alone (on the street, two distinct blocks within
        one road width). The paper's whole method is ``mode="intersections"``,
        ``location_rule="paper"``, ``orientation_method="linescan"``.
    orientation_method : {"default", "linescan"}
        Orientation estimator.
    read_gsd : float, optional
        Metres per pixel at which chips are read. Default: the imagery's native resolution when
        finer than the detector's GSD (at least 0.05 m), else the detector's GSD.
    tolerance_m : float
        Intersection consolidation tolerance (m) of the road model built from an OSM file
        (:func:`zebra_gis.roads.road_model_from_file`); ignored for a ``RoadModel``.
    network : {"drive", "drive_service"} or callable, keyword-only
        The streets of the road model built from an OSM file: ``drive`` (default) leaves service
        roads out, ``drive_service`` keeps them (crossings over a service road: a car park's
        entrance, a hospital's access); ignored for a ``RoadModel``.
    detector, classifier : path or model object, optional
        Models other than the shipped ones; ``classifier=False``: none (``cls_score`` NaN,
        ``cls_valid`` true: the rule then rests on the location check).
    threads : int
        onnxruntime intra-op threads.
    tta : int, optional
        Test-time augmentation views (1, 2, 4, 8) of the models loaded here (default: their
        metadata; the shipped detector uses 4, the four flips). Fewer views are faster and a little less precise.
    max_chips : int, optional
        Stop after this many chips (for previews).
    gdal_cache_mb : int
        GDAL raster block cache while reading chips (MB, 64 by default); bounds memory on large
        rasters. 8 MB already keeps a chip's blocks decoded once (a 12-bit orthophoto's chips
        read in 1.2 s instead of 9.9 s on a 200 m square); 256 MB added 260 MB to the sample run's peak.
    attribution : str, optional
        The imagery's attribution / copyright line, for ``run_info`` and the detected layers'
        descriptions; default: the source's (a tile folder's ``attribution.txt``, a GeoTIFF's
        ``TIFFTAG_COPYRIGHT``, an XYZ source's ``attribution=``).
    progress : callable, optional
        ``progress(done, total, message)``; return False to cancel (raises ``Cancelled``).

    Returns
    -------
    DetectionResult
    """
    import rasterio

    from zebra_gis import __version__
    from zebra_gis.imagery.geotiff import open_imagery

    with contextlib.ExitStack() as stack:
        # bound GDAL's block cache (5 % of RAM by default): memory must not grow with the area
        gdal_cache_mb = check_number("gdal_cache_mb", gdal_cache_mb, low=1, integer=True)
        # in bytes: rasterio hands an int GDAL_CACHEMAX to GDALSetCacheMax64 (256 was a 256-byte cache,
        # which decoded every block again for each band and each row of a decimated read)
        stack.enter_context(rasterio.Env(GDAL_CACHEMAX=gdal_cache_mb * 1024 * 1024))
        if mode not in ("intersections", "corridors"):
            raise OptionError(f"mode must be 'intersections' or 'corridors', not {mode!r}")
        # every option is checked before minutes of work, not when the result is assembled
        if not isinstance(osm, RoadModel):
            check_path(osm, "osm (an OSM file or a RoadModel)")
        check_progress(progress)
        check_rule(rule)
        check_location_rule(location_rule, option="location_rule")
        check_orientation_method(orientation_method)
        # the ranges the command line and QGIS give these options (zebra_gis.ranges)
        if cls_threshold is not None:
            cls_threshold = ranges.CLS_THRESHOLD.check(cls_threshold)
        if score_threshold is not None:
            score_threshold = ranges.SCORE_THRESHOLD.check(score_threshold)
        if chip_size_m is not None:
            chip_size_m = check_number("chip_size_m", chip_size_m, low=0, low_open=True)
        if read_gsd is not None:
            read_gsd = check_number("read_gsd", read_gsd, low=0, low_open=True)
        if max_chips is not None:
            max_chips = check_number("max_chips", max_chips, low=1, integer=True)
        overlap_m = check_number("overlap_m", overlap_m, low=0)
        if osm_margin_m is not None:
            osm_margin_m = ranges.OSM_MARGIN_M.check(osm_margin_m)
        if bbox is not None:
            from zebra_gis.osm import as_bbox

            bbox = as_bbox(bbox)
        out_crs = output_crs(crs)  # None: the metric CRS (crs None or "utm", as the CLI's --crs utm)
        src = open_imagery(imagery)  # after the options: a wrong option is named before a missing file
        if src is not imagery:
            stack.callback(src.close)  # close what we opened, also on errors
        from zebra_gis.detect import load_models

        # the models too (a wrong --detector path fails here, before the road model is built)
        det_model, cls_model = load_models(detector, classifier, threads=threads, tta=tta)
        if cls_threshold is None:
            cls_threshold = float(getattr(cls_model, "threshold", 0.5)) if cls_model is not None else 0.5
        t_start = time.perf_counter()
        times: dict[str, float] = {}

        # --- inputs ---------------------------------------------------------------------------------
        t0 = time.perf_counter()
        if getattr(src, "crs", None) is None:
            raise NoGeoreferenceError(f"{imagery} has no CRS; georeference it first")
        img_bounds = src.bounds_lonlat()
        osm_bbox = bbox
        iw, is_, ie, in_ = img_bounds
        if bbox is not None and iw < ie and not (bbox[0] < ie and bbox[2] > iw and bbox[1] < in_ and bbox[3] > is_):
            # before the OSM data are read: the error is the bbox's, not the OSM file's
            sw = (bbox[1], bbox[0], bbox[3], bbox[2])  # latitude first (lat, lon is GPS's and many tools' order)
            swapped = (sw[0] < ie and sw[2] > iw and sw[1] < in_ and sw[3] > is_)
            raise EmptyAreaError(
                f"the bbox {','.join(f'{v:.5f}' for v in bbox)} does not overlap the imagery (lon "
                f"{iw:.5f}..{ie:.5f}, lat {is_:.5f}..{in_:.5f}); "
                + (f"it gives latitude before longitude: the bbox is W,S,E,N, longitude first "
                   f"({','.join(f'{v:.5f}' for v in sw)})" if swapped else
                   "give a bbox (W,S,E,N in degrees) inside the imagery, or leave --bbox out to process all of it"))
        if bbox is not None and not isinstance(osm, RoadModel):
            # the streets bounding the bbox need the blocks beyond it: without them a crossing on
            # such a street has a block on one side only and fails the location check
            if osm_margin_m is None:
                osm_bbox = None
            elif bbox[0] < bbox[2] and bbox[1] < bbox[3]:
                osm_bbox = bbox_buffered_m(bbox, float(osm_margin_m))
                log.info("using the OSM data within %g m of the bbox: %s", osm_margin_m,
                         ",".join(f"{v:.5f}" for v in osm_bbox))
        elif osm_margin_m is not None and not isinstance(osm, RoadModel):
            # (W > E: a raster across the antimeridian, whose OSM data is read whole)
            if 0 < ie - iw < 0.5 and 0 < in_ - is_ < 0.5:
                osm_bbox = bbox_buffered_m(img_bounds, float(osm_margin_m))
                log.info("using the OSM data within %g m of the imagery: bbox %s", osm_margin_m,
                         ",".join(f"{v:.5f}" for v in osm_bbox))
        report(progress, 0, 1, "loading OSM")
        if isinstance(osm, RoadModel):
            model = osm
            given = pyproj.CRS.from_user_input(model.crs)
            for name in ("roads", "intersections", "blocks", "osm_crossings"):
                layer = getattr(model, name)
                if len(layer) and (layer.crs is None or pyproj.CRS.from_user_input(layer.crs) != given):
                    raise CRSError(f"the road model's {name} are in {getattr(layer.crs, 'name', None)}, not in "
                                   f"its crs {given.name}; give every layer in model.crs (or build the model "
                                   "with road_model_from_file)")
        else:
            try:
                model = road_model_from_file(osm, bbox=osm_bbox, tolerance_m=tolerance_m, network=network,
                                             progress=progress)
            except EmptyAreaError as exc:
                if bbox is not None:
                    raise EmptyAreaError(
                        f"no streets of {Path(osm).name} in the bbox {','.join(f'{v:.5f}' for v in bbox)} "
                        f"(nor within {float(osm_margin_m or 0):g} m of it; {exception_summary(exc, limit=400)}); "
                        "check the bbox (W,S,E,N in degrees) against the OSM file") from None
                db = getattr(exc, "data_bounds", None)
                # (without a bbox, osm_bbox is set only where osm_margin_m is not None)
                if osm_bbox is None or osm_margin_m is None or db is None:  # not a question of where: e.g. a file without streets
                    raise
                raise EmptyAreaError(
                    f"no OSM data of {Path(osm).name} within {float(osm_margin_m):g} m of the imagery (lon "
                    f"{iw:.5f}..{ie:.5f}, lat {is_:.5f}..{in_:.5f}); the file covers lon {db[0]:.5f}..{db[2]:.5f}, "
                    f"lat {db[1]:.5f}..{db[3]:.5f}: use imagery and OSM data of the same place"
                    + _tms_hint(src, is_, in_, db[1], db[3])) from None
        times["roads_s"] = time.perf_counter() - t0
        mcrs = pyproj.CRS.from_user_input(model.crs)
        to_m = pyproj.Transformer.from_crs(4326, mcrs, always_xy=True)
        w, s, e, n = img_bounds
        if len(model.roads):
            # an XYZ service covers the whole world: look only where the roads are
            rw, rs, re_, rn = model.roads.to_crs(4326).total_bounds
            w, s, e, n = max(w, rw - 0.01), max(s, rs - 0.01), min(e, re_ + 0.01), min(n, rn + 0.01)
        if not (w < e and s < n):
            w, s, e, n = img_bounds
        img_area = _lonlat_box_in(to_m, (w, s, e, n))
        bbox_area = None
        if bbox is not None:
            bbox_area = _lonlat_box_in(to_m, bbox)
            img_area = img_area.intersection(bbox_area)
        # on the imagery's own extent (within the bbox): img_area is cut to the roads for a service
        # covering the world, whose own extent says nothing (its padding lay "beyond the data")
        outside = 0.0
        if 0 < ie - iw < 90 and 0 < in_ - is_ < 90:
            own = _lonlat_box_in(to_m, img_bounds)
            outside = _share_outside_osm(own if bbox_area is None else own.intersection(bbox_area),
                                         model.stats.get("data_extent"), to_m)
        if outside > 0.05:
            de = model.stats["data_extent"]
            log.warning("%.0f%% of the imagery lies beyond the OSM data (its streets end at lon %.5f..%.5f, lat "
                        "%.5f..%.5f): no chip is cut there, and crossings near that edge may fail the location "
                        "check (their blocks are cut off); use OSM data covering the imagery", 100 * outside,
                        de[0], de[2], de[1], de[3])
        roads_bounds = shapely.box(*model.roads.total_bounds) if len(model.roads) else None
        if roads_bounds is None or img_area.is_empty or not img_area.intersects(roads_bounds):
            ow, os_, oe, on = (float(v) for v in gpd.GeoSeries([roads_bounds], crs=mcrs).to_crs(4326).total_bounds) if roads_bounds is not None else (math.nan,) * 4
            raise EmptyAreaError(
                f"the imagery (lon {w:.5f}..{e:.5f}, lat {s:.5f}..{n:.5f}) does not overlap the OSM roads "
                f"(lon {ow:.5f}..{oe:.5f}, lat {os_:.5f}..{on:.5f}); use imagery and OSM data of the same place"
                + _tms_hint(src, s, n, os_, on)
            )

        # --- chips ----------------------------------------------------------------------------------
        if mode == "intersections":
            size = chip_size_m or 72.0
            inter = model.intersections
            if len(inter):
                inter = inter[inter.geometry.within(img_area.buffer(size / 2))]
            if len(inter) == 0:
                raise EmptyAreaError(
                    "no intersections inside the imagery; use --mode corridors for streets without "
                    "intersections, or imagery covering a street junction"
                )
            chips = intersection_chips(inter, size_m=size)
        else:
            size = chip_size_m or 64.0
            chips = corridor_chips(model.roads, size_m=size, overlap_m=overlap_m, area=img_area)
            if len(chips) == 0:
                raise EmptyAreaError("no carriageway inside the imagery; check the bbox and the imagery extent")
        if max_chips is not None:
            chips = chips.iloc[:max_chips]
        chips = chips.reset_index(drop=True)

        if score_threshold is None:
            score_threshold = float(det_model.score_threshold_verified if rule == "both" else det_model.score_threshold)
        model_gsd = float(det_model.gsd)
        if read_gsd is None:
            # read at the imagery's own resolution when it is finer than the detector's (the
            # detector downsamples internally; orientation and the classifier gain from detail)
            native = getattr(src, "native_gsd_m", None)
            native = float(native()) if callable(native) else 0.1
            read_gsd = min(model_gsd, max(native, 0.05))
            finest = getattr(src, "finest_gsd_m", None)  # a tile service: its max zoom at the chips' latitude
            if callable(finest) and len(chips):
                from zebra_gis.geo import transformer

                lat = float(transformer(mcrs, 4326).transform(float(chips.iloc[0].cx), float(chips.iloc[0].cy))[1])
                native = float(finest(lat))
                if getattr(src, "max_zoom_assumed", False) and native > 1.2 * model_gsd:
                    log.warning("the tile service is read at zoom %d (%.2f m/px here), the default for a URL; if it "
                                "serves finer tiles (orthophoto services often have zoom 20-21), pass --max-zoom "
                                "(max_zoom=)", getattr(src, "max_zoom", None), native)
            coarse = coarse_imagery_warning(native)
            if coarse:
                log.warning("%s", coarse)
            log.info("imagery at %.3f m/px, chips read at %.3f m/px (the detector runs at %.2f m/px)%s", native,
                     read_gsd, model_gsd, "; a raster this fine reads faster with overviews (gdaladdo -r average)"
                     if native < 0.6 * read_gsd and getattr(src, "overview_factors", None) == [] else "")
        gsd = float(read_gsd)
        model_version = str(getattr(det_model, "version", ""))
        if hasattr(src, "plan_chip") and len(chips):
            # a tile service: fail once, clearly, when a chip would need too many tiles
            c0 = chips.iloc[0]
            src.plan_chip((c0.cx, c0.cy), size_m=c0.size_m, gsd=gsd, crs=mcrs)

        # --- per chip ---------------------------------------------------------------------------------
        rows: list[dict] = []
        chip_status: list[str] = []
        chip_ndet: list[int] = []
        chip_seen: list[Any] = []  # the part of each chip with imagery (not_imaged beyond it)
        read_errors: list[str] = []
        times.update(read_s=0.0, detect_s=0.0, classify_s=0.0, orient_s=0.0)
        total = len(chips)
        report(progress, 0, total, "detecting crossings")
        for k, ch in enumerate(chips.itertuples(index=False)):
            status, found, seen = _process_chip(
                src, ch, crs=mcrs, gsd=gsd, det_model=det_model, cls_model=cls_model,
                score_threshold=score_threshold, orientation_method=orientation_method,
                times=times, read_errors=read_errors,
            )
            chip_status.append(status)
            chip_seen.append(seen)
            chip_ndet.append(len(found))
            rows.extend(found)
            report(progress, k + 1, total, "detecting crossings")
        if chip_status and all(st in ("no_imagery", "read_error") for st in chip_status):
            if read_errors:
                raise ImageryError(f"no chip could be read from the imagery ({len(read_errors)} failed): {read_errors[0]}")
            tstats = getattr(src, "stats", None) or {}
            detail = ", ".join(f"{tstats[k]} {k}" for k in ("missing", "not_image", "corrupt", "failures")
                               if tstats.get(k))
            raise ImageryError(
                f"none of the {len(chip_status)} chips has imagery in {getattr(src, 'name', imagery)!r}"
                f"{f' (tiles: {detail})' if detail else ''}; check that the imagery covers the area (tile services: "
                "the URL template, --max-zoom and the service's coverage)")

        if len(read_errors) > _READ_ERRORS_LOGGED:
            log.warning("%d of %d chips could not be read (the chips layer's status read_error; the first %d "
                        "named above)", len(read_errors), len(chip_status), _READ_ERRORS_LOGGED)
        lost = tile_losses(getattr(src, "stats", None) or {})
        if lost:  # a tile service's holes: the chips there are partial, crossings in them may be missed
            log.warning("%s: the chips there are partial (see the chips layer); check the service's coverage, "
                        "quota or key", lost)

        # --- merge, verify, conflate ----------------------------------------------------------------
        t0 = time.perf_counter()
        rows = _nms(rows)
        if bbox_area is not None:
            # chips around an intersection reach up to half a chip beyond the bbox: keep what it holds
            n_all = len(rows)
            rows = [r for r in rows if bbox_area.contains(r["footprint"].centroid)]
            if len(rows) < n_all:
                log.info("%d detections outside the bbox dropped", n_all - len(rows))
        times["verify_s"] = time.perf_counter() - t0
        _orient_rows(rows, method=orientation_method, times=times, progress=progress)
        t0 = time.perf_counter()
        crossings = _crossings_frame(rows, mcrs, source=str(getattr(src, "name", imagery)), model_version=model_version)
        unmeasured = _drop_unmeasured_bearings(crossings)  # the location check then walks square to the road
        # the extent of the street data: a crossing on a street along its edge passes (data_edge); with
        # osm_way_id / road_name, the OSM way the crossing lies on, of its segment's ways (roads.ways_at)
        crossings = verify_location(crossings, blocks=model.blocks, roads=model.roads, rule=location_rule,
                                    extent=model.data_extent_polygon())
        _bearings_from_road(crossings, unmeasured)
        crossings["footprint_diff_deg"] = _footprint_diff_deg(
            [r["footprint"] for r in rows], crossings["crossing_bearing_deg"].to_numpy(dtype=float), mcrs)
        crossings["cls_valid"] = (classifier_decision(crossings["cls_score"], threshold=cls_threshold)
                                  if cls_model is not None else True)
        crossings = decide(crossings, rule=rule)
        crossings["skew_deg"] = [
            skew_to_road_deg(a, b) for a, b in zip(crossings["crossing_bearing_deg"], crossings["road_bearing_deg"], strict=True)
        ]
        _attach_intersections(crossings, model.intersections)
        crossings, osm_cr = conflate_with_osm(crossings, model.osm_crossings, roads=model.roads)
        crossings["crossing_control"] = crossing_control(crossings, model.osm_crossings)
        links = links_from_crossings(crossings[crossings["verified"]], model.blocks, roads=model.roads)
        times["verify_s"] += time.perf_counter() - t0

        chips = chips.assign(status=chip_status + ["skipped"] * (len(chips) - len(chip_status)))
        # raw detections per chip (before duplicates of overlapping chips are merged and the bbox
        # applied), and the crossings kept with this chip as theirs (the best-scoring view)
        chips["n_detections"] = chip_ndet + [0] * (len(chips) - len(chip_ndet))
        chips["n_crossings"] = chips["chip_id"].map(crossings["chip_id"].value_counts()).fillna(0).astype(np.int64)
        # OSM crossings outside what the detector saw (the OSM margin, chips without imagery, and the
        # part of a partial chip without pixels: a nodata collar or hole): not_imaged
        seen_area = shapely.union_all([g for g in chip_seen if g is not None])
        osm_cr = mark_not_imaged(osm_cr, seen_area.intersection(bbox_area) if bbox_area is not None else seen_area)
        footprints = gpd.GeoDataFrame(
            crossings.drop(columns="geometry"),
            geometry=gpd.GeoSeries([r["footprint"] for r in rows], crs=mcrs) if rows else gpd.GeoSeries([], crs=mcrs),
            crs=mcrs,
        )
        # road_edge_id: the roads layer's edge_id of the street the crossing lies on (a route planner's join)
        footprints = footprints[["crossing_id", "score", "cls_score", "status", "verified", "crossing_bearing_deg",
                                 "footprint_diff_deg", "road_edge_id", "osm_way_id", "road_name", "geometry"]]
        layers = {
            "crossings": crossings[list(CROSSING_COLUMNS) + ["geometry"]],
            "crossing_footprints": footprints,
            "crossing_links": links,
            # copies: the result's layers are not the (frozen) road model's own objects
            "intersections": model.intersections.copy(),
            "blocks": model.blocks.copy(),
            "roads": model.roads.copy(),
            "chips": chips,
            "osm_crossings": osm_cr,
        }
        out_crs = mcrs if out_crs is None else out_crs
        if out_crs != mcrs:
            from zebra_gis.geo import crs_area_warning

            warning = crs_area_warning(out_crs, model.roads.total_bounds, mcrs) if len(model.roads) else None
            if warning:
                log.warning("%s", warning)
            layers = {k: v.to_crs(out_crs) for k, v in layers.items()}
        times["total_s"] = time.perf_counter() - t_start
        stats = {
            "chips": int(len(chips)),
            "chips_no_imagery": int((chips["status"] == "no_imagery").sum()),
            "chips_read_error": int((chips["status"] == "read_error").sum()),
            "detections": int(len(crossings)),
            "verified": int(crossings["verified"].sum()) if len(crossings) else 0,
            "new": int(((crossings["osm_status"] == "new") & crossings["verified"]).sum()) if len(crossings) else 0,
            "links": int(len(links)),
            "imagery_beyond_osm_share": round(outside, 4),
            "megapixels": float(sum((c.size_m / gsd) ** 2 for c in chips.itertuples()) / 1e6),
            **{f"time_{k}": round(v, 3) for k, v in times.items()},
        }
        run_info = {
            # absolute paths: export-osm and other tools find the inputs from another folder
            "osm": _input_name(osm) if not isinstance(osm, RoadModel) else "RoadModel",
            "imagery": _input_name(getattr(src, "name", imagery)),
            "mode": mode,
            "network": model.stats.get("network") if isinstance(osm, RoadModel) else network
            if isinstance(network, str) else getattr(network, "__name__", "custom"),
            "bbox": list(bbox) if bbox is not None else None,
            "osm_bbox": [round(v, 7) for v in osm_bbox] if osm_bbox is not None else None,
            # (W, S, E, N) the street data covers: the location check's edge of the data
            "osm_data_extent": model.stats.get("data_extent"),
            "chip_size_m": size,
            "chip_overlap_m": overlap_m if mode == "corridors" else None,
            "gsd_m": gsd,
            "model_gsd_m": model_gsd,
            "score_threshold": score_threshold,
            "cls_threshold": cls_threshold,
            "rule": rule,
            "location_rule": location_rule,
            "orientation_method": orientation_method,
            "model_version": model_version,
            "detector_file": _model_file(det_model),
            "classifier_file": _model_file(cls_model),
            "classifier_version": str(getattr(cls_model, "version", "")) if cls_model is not None else None,
            "detector_tta": int(getattr(det_model, "tta", 1)),
            "metric_crs": mcrs.to_string(),
            "output_crs": out_crs.to_string(),
            "zebra_gis": __version__,
            "attribution": attribution or getattr(src, "attribution", None),
            "osm_attribution": OSM_ATTRIBUTION,
            "imagery_crs": _crs_name(getattr(src, "crs", None)),
            "imagery_datum_note": getattr(src, "datum_note", None),
            "imagery_synthetic": bool(getattr(src, "synthetic", False)),
            "imagery_stats": dict(getattr(src, "stats", {}) or {}),
            **{f"stat_{k}": v for k, v in stats.items()},
        }
        return DetectionResult(layers=layers, crs=mcrs, stats=stats, run_info=run_info)


def _model_file(model: Any) -> str | None:
    """File name of a loaded model (``None`` without one), for ``run_info``."""
    path = getattr(getattr(model, "model", None), "path", None)
    return Path(path).name if path is not None else None


#: Chips whose read error is logged in full (a corrupt file fails every chip; the rest at debug level).
_READ_ERRORS_LOGGED = 3


def _process_chip(
    src: Any,
    ch: Any,
    *,
    crs: pyproj.CRS,
    gsd: float,
    det_model: Any,
    cls_model: Any,
    score_threshold: float | None,
    orientation_method: str,
    times: dict[str, float],
    read_errors: list[str],
) -> tuple[str, list[dict], Any]:
    """Read one chip, detect, classify and orient; return its status, detection rows and the area it saw.

    Adds the stage wall times to ``times``; a read failure is logged and appended to
    ``read_errors`` (the chip is then ``read_error``: a corrupt file or tile, not a hole). The
    area seen is the chip's footprint, the part of it with pixels for a partial chip
    (:func:`_valid_area`), None for a chip without imagery.
    """
    ta = time.perf_counter()
    cov = src.coverage_fraction((ch.cx, ch.cy), ch.size_m, crs)
    if cov <= 0.0:
        return "no_imagery", [], None
    try:
        chip = src.read_chip((ch.cx, ch.cy), size_m=ch.size_m, gsd=gsd, crs=crs, id=ch.chip_id)
    except ImageryError as exc:
        # the first few in full; a corrupt file fails every chip (68 lines on the sample)
        (log.warning if len(read_errors) < _READ_ERRORS_LOGGED else log.debug)("chip %s: %s", ch.chip_id, exc)
        read_errors.append(str(exc))
        return "read_error", [], None
    tb = time.perf_counter()
    times["read_s"] += tb - ta
    valid_frac = float(chip.valid.mean()) if chip.valid is not None else cov
    if valid_frac <= 0.0:
        return "no_imagery", [], None
    status = "processed" if min(cov, valid_frac) >= 0.999 else "partial"
    seen = ch.geometry if status == "processed" or chip.valid is None else _valid_area(chip, ch.geometry)
    dets = det_model.detect_chip(chip, score_threshold=score_threshold)
    tc = time.perf_counter()
    times["detect_s"] += tc - tb
    if cls_model is None:  # classifier=False
        probs = np.full(len(dets), np.nan)
    else:
        probs = np.asarray(cls_model.classify(chip, dets), dtype=float) if dets else np.zeros(0)
    td = time.perf_counter()
    times["classify_s"] += td - tc
    found = []
    tile_at = getattr(src, "tile_at", None)
    for d, prob in zip(dets, probs, strict=True):
        poly_px = d.polygon
        cpx = poly_px.centroid
        wx, wy = chip.pixel_to_world(*np.asarray(poly_px.exterior.coords).T)
        minx, miny, maxx, maxy = poly_px.bounds
        edge_px = min(minx, miny, chip.width - maxx, chip.height - maxy)
        footprint = Polygon(zip(wx, wy, strict=True))
        # a mosaic of tiles names the tile under the crossing (provenance for the reviewer)
        tile = tile_at(footprint.centroid.x, footprint.centroid.y, crs) if tile_at is not None else None
        found.append(
            {
                "footprint": footprint,
                "source_image": str(tile or chip.source or getattr(src, "name", "")),
                "score": float(d.score),
                "cls_score": float(prob),
                "chip_id": ch.chip_id,
                "edge_margin_m": float(edge_px * chip.gsd),
                "intersection_id": int(ch.intersection_id),
                # measured once duplicates are merged (_orient_rows): the window is small, the chip is not kept
                _PENDING: (orientation_window(chip, footprint=poly_px), chip.transform, chip.crs, (cpx.x, cpx.y)),
            }
        )
    times["orient_s"] += time.perf_counter() - td
    return status, found, seen


def _valid_area(chip: Any, footprint: Any, *, cell_m: float = 1.0) -> Any:
    """The part of ``footprint`` (a chip's polygon) where ``chip`` has pixels, in the chip's CRS.

    Cells of about ``cell_m`` with any valid pixel count as seen (a crossing's paint reaching into
    them was in view); an OSM crossing beyond them lies where the imagery has no data (a nodata
    collar or hole of a partial chip) and is ``not_imaged``, not ``not_seen``.
    """
    from affine import Affine
    from rasterio.features import shapes
    from shapely.geometry import shape

    valid = np.asarray(chip.valid, dtype=bool)
    k = max(1, int(round(cell_m / float(chip.gsd))))
    h, w = valid.shape
    padded = np.zeros((-(-h // k) * k, -(-w // k) * k), dtype=bool)
    padded[:h, :w] = valid
    cells = np.asarray(padded.reshape(padded.shape[0] // k, k, padded.shape[1] // k, k).any(axis=(1, 3)))
    polys = [shape(g) for g, _ in shapes(cells.astype(np.uint8), mask=cells, transform=chip.transform @ Affine.scale(k))]
    if not polys:
        return None
    seen = shapely.union_all(polys).intersection(footprint)
    # polygons only (an edge the footprint touches is a line: a collection, which older GEOS
    # builds refuse in predicates)
    parts = [g for g in shapely.get_parts(seen) if g.geom_type == "Polygon"]
    return shapely.union_all(parts) if parts else None


def _drop_unmeasured_bearings(crossings: gpd.GeoDataFrame) -> np.ndarray:
    """Set the bearings of detections whose orientation has no stripe evidence (confidence 0: fewer
    than two stripes, or no stripe fit) to NaN, in place; returns which rows they are. Their angle
    can be anything (a verified crossing in Monaco pointed 70° off, one 0.3 m stripe measured)."""
    unmeasured = ~(crossings["orientation_confidence"].to_numpy(dtype=float) > 0.0)
    crossings.loc[unmeasured, ["crossing_bearing_deg", "stripe_bearing_deg"]] = np.nan
    return unmeasured


def _bearings_from_road(crossings: gpd.GeoDataFrame, unmeasured: np.ndarray) -> None:
    """Give the ``unmeasured`` detections the direction of the road at them, in place: walking
    square to it (``orientation_method`` ``"road"``, ``band_measured`` False); those without a
    road keep NaN."""
    road = crossings["road_bearing_deg"].to_numpy(dtype=float)
    take = unmeasured & np.isfinite(road)
    if take.any():
        crossings.loc[take, "crossing_bearing_deg"] = np.mod(road[take] + 90.0, 180.0)
        crossings.loc[take, "stripe_bearing_deg"] = np.mod(road[take], 180.0)
        crossings.loc[take, "orientation_method"] = "road"
        crossings.loc[take, "band_measured"] = False
        log.info("%d detection(s) without measurable stripes: walking direction square to the road", int(take.sum()))


#: Above this ``footprint_diff_deg`` (degrees) a walking direction not checked against the band
#: (``band_measured`` False) is flagged as unreliable in the docs: on the demo it flags all 8 such
#: crossings more than 5° off (6 diagonal crossings 10.7-32.8° off, 2 faint zebras 6.9° and 7.3°)
#: and 2 of the 21 others (0.4° and 0.6° off; the 19 not flagged are at most 1.8° off)
FOOTPRINT_DIFF_FLAG_DEG = 5.0


#: A detection row's orientation window (with its chip's transform, CRS and the footprint's
#: centre in chip pixels), measured by :func:`_orient_rows` after the merge
_PENDING = "_orientation_window"


def _orient_rows(rows: list[dict], *, method: str, times: dict[str, float],
                 progress: ProgressCallback | None) -> None:
    """Measure the orientation of the detections kept by the merge, in place."""
    t0 = time.perf_counter()
    report(progress, 0, len(rows), "orienting crossings")
    for k, r in enumerate(rows):
        window, transform, crs, at = r.pop(_PENDING)
        ori = orient_window(window, method=method)
        r.update({
            "crossing_bearing_deg": float(image_angle_to_bearing(ori.crossing_angle_deg, transform, crs, at=at)),
            "stripe_bearing_deg": float(image_angle_to_bearing(ori.stripe_angle_deg, transform, crs, at=at)),
            "orientation_method": ori.method,
            "orientation_confidence": float(ori.confidence),
            "band_measured": bool(ori.band_measured),
            "stripe_count": int(ori.stripe_count),
            "stripe_period_m": float(ori.stripe_period_m),
            "crossing_length_m": float(ori.crossing_length_m),
            "crossing_width_m": float(ori.crossing_width_m),
        })
        report(progress, k + 1, len(rows), "orienting crossings")
    times["orient_s"] += time.perf_counter() - t0


def _share_outside_osm(area: Any, extent: Any, to_m: pyproj.Transformer) -> float:
    """Share of ``area`` (metric polygon) beyond the OSM data's ``extent`` (W, S, E, N degrees); 0
    when either is unknown or empty."""
    if extent is None or area is None or area.is_empty or area.area <= 0:
        return 0.0
    w, s, e, n = extent
    if not (w < e and s < n):
        return 0.0
    covered = area.intersection(_lonlat_box_in(to_m, extent))
    return max(0.0, float(1.0 - covered.area / area.area))  # (-2.2e-16 was written as -0.0)


def _lonlat_box_in(to_m: pyproj.Transformer, bbox: Any) -> Polygon:
    """The (W, S, E, N) box in degrees as a polygon of its corners in ``to_m``'s metric CRS."""
    w, s, e, n = bbox
    xs, ys = to_m.transform([w, e, e, w], [s, s, n, n])
    return Polygon(zip(xs, ys, strict=True))


def _tms_hint(src: Any, s: float, n: float, data_s: float, data_n: float) -> str:
    """The TMS fix for a local tile folder whose latitudes ``s..n``, mirrored across the equator,
    meet the OSM data's ``data_s..data_n`` (gdal2tiles writes TMS rows without ``--xyz``); else ""."""
    if not (getattr(src, "local", False) and math.isfinite(data_s) and math.isfinite(data_n)):
        return ""
    if not (-n <= data_n and -s >= data_s):
        return ""
    return (f"; a tile folder whose rows are in TMS order (gdal2tiles without --xyz: lat {-n:.5f}..{-s:.5f} "
            "mirrored) is read with the template FOLDER/{z}/{x}/{-y}.png")


def _crs_name(crs: Any) -> str | None:
    """A CRS as ``EPSG:n`` when it has a code, else its name (for run_info)."""
    if crs is None:
        return None
    c = pyproj.CRS.from_user_input(crs)
    code = c.to_epsg()
    return f"EPSG:{code}" if code else c.name


def _input_name(x: Any) -> str:
    """An input as run_info records it: the absolute path of a local file or folder, else as given
    (a URL template, a glob)."""
    try:
        p = Path(str(x))
        return str(p.resolve()) if p.exists() else str(x)
    except (OSError, ValueError):
        return str(x)


#: Column types of a crossings layer without rows (the others are float): the same schema as a run
#: that found crossings, so layers of several runs can be appended and QGIS filters keep working
_EMPTY_CROSSING_DTYPES = {
    **dict.fromkeys(("crossing_id", "stripe_count", "n_chips", "road_edge_id", "osm_way_id"), "int64"),
    "band_measured": "bool",
    **dict.fromkeys(("orientation_method", "road_name", "loc_rule", "osm_status", "osm_match_type", "osm_crossing",
                     "crossing_control", "chip_id", "source_image", "model_version"), "str"),
}


def _crossings_frame(rows: list[dict], crs, *, source: str, model_version: str) -> gpd.GeoDataFrame:
    cols = [c for c in CROSSING_COLUMNS]
    if not rows:
        df = pd.DataFrame({c: pd.Series(dtype=_EMPTY_CROSSING_DTYPES.get(c, "float64")) for c in cols})
        return gpd.GeoDataFrame(df, geometry=gpd.GeoSeries([], crs=crs), crs=crs)
    df = pd.DataFrame([{k: v for k, v in r.items() if k not in ("footprint",)} for r in rows])
    df.insert(0, "crossing_id", np.arange(1, len(df) + 1, dtype=np.int64))
    if "source_image" not in df:
        df["source_image"] = source
    df["source_image"] = df["source_image"].replace("", source)
    # a local file as run_info names it (absolute), so the field reads the same from any folder
    names = {v: _input_name(v) for v in df["source_image"].unique()}
    df["source_image"] = df["source_image"].map(names)
    df["model_version"] = model_version
    geom = gpd.GeoSeries([r["footprint"].centroid for r in rows], crs=crs)
    return gpd.GeoDataFrame(df, geometry=geom, crs=crs)


def _attach_intersections(crossings: gpd.GeoDataFrame, intersections: gpd.GeoDataFrame, max_m: float = 40.0) -> None:
    """Nearest intersection (within ``max_m``) and its traffic-signal flag, in place."""
    n = len(crossings)
    iid = crossings["intersection_id"].to_numpy(dtype=np.int64, copy=True) if n else np.zeros(0, np.int64)
    sig = np.zeros(n, dtype=bool)
    if n and len(intersections):
        in_idx, tree_idx = intersections.sindex.nearest(crossings.geometry.to_numpy(), max_distance=max_m, return_all=False)
        ids = intersections["intersection_id"].to_numpy()
        ts = intersections["traffic_signals"].to_numpy(dtype=bool) if "traffic_signals" in intersections else np.zeros(len(intersections), bool)
        iid[in_idx] = ids[tree_idx]
        sig[in_idx] = ts[tree_idx]
        far = np.setdiff1d(np.arange(n), in_idx)
        iid[far] = -1
    crossings["intersection_id"] = iid
    crossings["traffic_signals"] = sig


def write_result(
    result: DetectionResult,
    path: str | os.PathLike,
    *,
    overwrite: bool = False,
    graphml: str | os.PathLike | None = None,
) -> Path:
    """Write a :class:`DetectionResult` as one GeoPackage (atomically, styled, with run_info).

    Parameters
    ----------
    result : DetectionResult
        What :func:`detect_crossings` returned; its layers are written in ``LAYER_ORDER``.
    path : path
        The ``.gpkg`` to write (through a temporary file renamed into place).
    overwrite : bool
        Replace an existing ``path`` (and ``graphml``); otherwise an existing one raises
        :class:`~zebra_gis.errors.OutputExistsError` and nothing is written.
    graphml : path, optional
        Also write the pedestrian graph (blocks as nodes, crossing links as edges) as GraphML.

    Returns
    -------
    pathlib.Path
        The GeoPackage written.
    """
    from zebra_gis.export.atomic import check_output_path, same_file, write_both
    from zebra_gis.export.gpkg import collect_run_info, layer_descriptions, write_geopackage

    if not isinstance(result, DetectionResult):  # (None, a path: AttributeError 'run_info')
        raise InputTypeError(f"result must be the DetectionResult of detect_crossings, got {type(result).__name__}; "
                             "for layers of your own use zebra_gis.write_geopackage")
    # the run's inputs (recorded in run_info) are not outputs: `--out` naming the OSM file or the
    # orthophoto would replace the data the result came from
    from zebra_gis.imagery.mosaic import imagery_files

    inputs = [("the OSM input of the run", result.run_info.get("osm")),
              *(("the imagery of the run", f) for f in imagery_files(result.run_info.get("imagery")))]
    check_output_path(path, overwrite=overwrite, option="the GeoPackage", regular_file=True, suffixes=(".gpkg",),
                      inputs=inputs)

    def gpkg() -> Path:
        return write_geopackage(
            path, {k: result.layers[k] for k in LAYER_ORDER}, run_info=collect_run_info(**result.run_info), overwrite=overwrite,
            geometry_types=osm_crossing_geometry_types(result.layers["osm_crossings"]),
            descriptions=layer_descriptions(LAYER_ORDER, imagery=result.run_info.get("imagery"),
                                            imagery_attribution=result.run_info.get("attribution")),
        )

    if graphml is None:
        return gpkg()
    import networkx as nx

    from zebra_gis.export.graph import xml_safe_graph
    from zebra_gis.links import pedestrian_graph

    # both outputs or neither: check both paths first (the GeoPackage's above), then the graph
    # beside its target, the GeoPackage (atomically), and only then the graph moved into place
    if same_file(graphml, path):
        raise OptionError(f"the GraphML file and the GeoPackage need two paths, got {path} twice")
    gpath = check_output_path(graphml, overwrite=overwrite, option="the GraphML file", create_parent=True,
                              inputs=inputs)
    G = pedestrian_graph(result.layers["blocks"].to_crs(result.crs), result.layers["crossing_links"].to_crs(result.crs))
    G = xml_safe_graph(G, name=gpath.name)  # (a control character in a name made it unreadable)
    return write_both(path, gpkg, gpath, lambda t: nx.write_graphml(G, t), what="the GraphML file",
                      fix="choose a writable path for the GraphML file", overwrite=overwrite)
