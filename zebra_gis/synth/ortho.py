"""Whole-scene synthetic orthophotos with exact crossing labels: :func:`render_scene`, :func:`write_scene`.

The scene is laid out once (:func:`~zebra_gis.synth.scene.build_scene`) and painted tile by tile on a
north-up grid in the road model's UTM CRS; textures are world-anchored so tiles join without seams.
Label fractions (visible, shadowed, faded, occluded) are measured from the very masks the
rasteriser painted with, on the same pixel grid.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import geopandas as gpd
import numpy as np
import pandas as pd
from affine import Affine
from pyproj import CRS, Geod, Transformer
from shapely.geometry import Polygon

from zebra_gis.errors import EmptyAreaError, OptionError, OutputError, OutputExistsError
from zebra_gis.progress import ProgressCallback, report
from zebra_gis.synth.degrade import CameraParams, apply_camera, draw_camera
from zebra_gis.synth.inputs import scene_inputs
from zebra_gis.synth.options import GSD_RANGE_M, SynthOptions
from zebra_gis.synth.paint import render_window
from zebra_gis.synth.patches import _fractions
from zebra_gis.synth.scene import CrossingSpec, SceneGeometry, build_scene, rng_for

__all__ = ["Scene", "render_scene", "write_scene", "geographic_bearing_deg", "SYNTH_VERSION"]

log = logging.getLogger(__name__)

SYNTH_VERSION = "1.0"
_GEOD = Geod(ellps="WGS84")
_TILE = 1024


@dataclass
class Scene:
    """A rendered synthetic orthophoto and its ground truth.

    Attributes
    ----------
    image : numpy.ndarray
        ``uint8`` ``(H, W, 3)`` RGB.
    transform : affine.Affine
        Pixel → world (north-up, ``gsd`` metres per pixel).
    crs : pyproj.CRS
        Metric CRS (the road model's UTM zone).
    crossings : GeoDataFrame
        Painted crossings: footprint polygons and their attributes (see :func:`render_scene`).
    negatives : GeoDataFrame
        Hard negatives: footprint polygons with ``kind``.
    metadata : dict
        Seed, GSD, sun, CRS, bbox, options, camera parameters, version.
    geometry : SceneGeometry
        The laid-out scene (for re-rendering windows, e.g. training patches).
    """

    image: np.ndarray
    transform: Affine
    crs: CRS
    crossings: gpd.GeoDataFrame
    negatives: gpd.GeoDataFrame
    metadata: dict
    geometry: SceneGeometry | None = field(default=None, repr=False)


def geographic_bearing_deg(x: float, y: float, v: tuple[float, float], crs: Any, *, undirected: bool = True) -> float:
    """True-north azimuth of grid direction ``v`` at ``(x, y)``: two points 1 m apart → lon/lat →
    :class:`pyproj.Geod` forward azimuth (so grid convergence is accounted for).

    Parameters
    ----------
    x, y : float
        The point, in ``crs`` (metres in the scene's UTM CRS).
    v : (float, float)
        Direction in grid coordinates ``(dx, dy)``, a unit vector (e.g. a crossing's ``u`` or
        ``d``); the azimuth is taken between ``(x, y) - v`` and ``(x, y) + v``.
    crs : CRS-like
        The CRS of ``x``, ``y`` and ``v`` (anything :meth:`pyproj.CRS.from_user_input` takes).
    undirected : bool, keyword-only
        Return the azimuth modulo 180 (a line's bearing, ``v`` and ``-v`` alike) rather than
        modulo 360.

    Returns
    -------
    float
        Degrees clockwise from true north, in [0, 180) (undirected) or [0, 360).
    """
    tr = Transformer.from_crs(CRS.from_user_input(crs), 4326, always_xy=True)
    lon, lat = tr.transform([x - v[0], x + v[0]], [y - v[1], y + v[1]])
    az, _, _ = _GEOD.inv(lon[0], lat[0], lon[1], lat[1])
    return float(az % 180.0 if undirected else az % 360.0)


def _pt(T: Affine, x: float, y: float) -> tuple[float, float]:
    return T.a * x + T.b * y + T.c, T.d * x + T.e * y + T.f


def _frame(T: Affine, width: int, height: int):
    return Polygon([_pt(T, 0, 0), _pt(T, width, 0), _pt(T, width, height), _pt(T, 0, height)])


def _grid(extent, gsd: float) -> tuple[Affine, int, int]:
    x0 = math.floor(extent[0] / gsd) * gsd
    y1 = math.ceil(extent[3] / gsd) * gsd
    w = int(math.ceil((extent[2] - x0) / gsd))
    h = int(math.ceil((y1 - extent[1]) / gsd))
    return Affine(gsd, 0.0, x0, 0.0, -gsd, y1), w, h


def crossing_records(geom: SceneGeometry, transform: Affine, width: int, height: int) -> list[dict]:
    """Label rows for the crossings of ``geom`` inside the grid, fractions from the rendering masks."""
    gsd = transform.a
    frame = _frame(transform, width, height)
    rows = []
    for cs in geom.crossings:
        fp = Polygon(cs.footprint())
        if not fp.intersects(frame):
            continue
        # re-render the crossing's neighbourhood on the same pixel grid and read its masks
        minx, miny, maxx, maxy = fp.bounds
        inv = ~transform
        ca, ra = _pt(inv, minx, maxy)
        cb, rb = _pt(inv, maxx, miny)
        c0 = max(0, int(math.floor(ca)) - 4)
        r0 = max(0, int(math.floor(ra)) - 4)
        c1 = min(width, int(math.ceil(cb)) + 4)
        r1 = min(height, int(math.ceil(rb)) + 4)
        if c1 <= c0 or r1 <= r0:
            continue
        T = transform @ Affine.translation(c0, r0)
        r = render_window(geom, T, c1 - c0, r1 - r0, want_masks=False)
        m = r.crossing_masks.get(cs.crossing_id)
        fr = _fractions(m) if m is not None else _fractions({"stripes": np.zeros((1, 1)), "occlusion": None,
                                                             "wear": None, "shadow": None})
        rows.append(_row(cs, geom, fp, fr, gsd))
    return rows


def _row(cs: CrossingSpec, geom: SceneGeometry, fp: Polygon, fr: dict, gsd: float) -> dict:
    x, y = cs.center
    return {
        "crossing_id": int(cs.crossing_id),
        "osm_id": int(cs.osm_id),
        "source": cs.source,
        "crossing_bearing_deg": geographic_bearing_deg(x, y, cs.d, geom.crs),
        "stripe_bearing_deg": geographic_bearing_deg(x, y, cs.u, geom.crs),
        "crossing_grid_bearing_deg": float(math.degrees(math.atan2(cs.d[0], cs.d[1])) % 180.0),
        "stripe_grid_bearing_deg": float(math.degrees(math.atan2(cs.u[0], cs.u[1])) % 180.0),
        "stripe_count": int(cs.stripe_count),
        "stripe_width_m": float(cs.stripe_width_m),
        "gap_m": float(cs.gap_m),
        "stripe_length_m": float(cs.stripe_length_m),
        "road_width_m": float(cs.road_width_m),
        "style": cs.style,
        "skew_deg": float(cs.skew_deg),
        "wear": float(cs.wear),
        "degradations": ",".join(cs.degradations),
        "visible_fraction": round(fr["visible_fraction"], 4),
        "shadow_fraction": round(fr["shadow_fraction"], 4),
        "faded_fraction": round(fr["faded_fraction"], 4),
        "occluded_fraction": round(fr["occluded_fraction"], 4),
        "paint_rgb": ",".join(f"{v:.0f}" for v in cs.paint_rgb),
        "center_x": float(x),
        "center_y": float(y),
        "geometry": fp,
    }


def render_scene(
    road_model_or_path: Any,
    *,
    bbox: tuple[float, float, float, float] | None = None,
    gsd: float = 0.1,
    seed: int = 0,
    options: SynthOptions | None = None,
    progress: ProgressCallback | None = None,
) -> Scene:
    """Render a synthetic orthophoto of real OSM streets with exact crossing ground truth.

    Parameters
    ----------
    road_model_or_path : RoadModel, SceneInputs or path
        A road model (:func:`zebra_gis.roads.road_model_from_file`) or an OSM file.
    bbox : tuple of float, optional
        ``(W, S, E, N)`` degrees (EPSG:4326) of the area to render; default: the road extent.
    gsd : float
        Ground sampling distance, 0.05–0.30 m/px.
    seed : int
        Seed of every random choice (same seed → identical pixels).
    options : SynthOptions, optional
        What to draw and which degradations to apply.
    progress : ProgressCallback, optional

    Returns
    -------
    Scene
        ``crossings`` columns: ``crossing_id``, ``osm_id`` (−1 for arm crossings),
        ``crossing_bearing_deg`` (walking direction, true north, [0, 180)), ``stripe_bearing_deg``,
        ``stripe_count``, ``stripe_width_m``, ``gap_m``, ``stripe_length_m``, ``style``,
        ``skew_deg``, ``visible_fraction``, ``shadow_fraction``, ``faded_fraction``,
        ``occluded_fraction`` and more; geometry: the painted footprint polygon.
    """
    lo, hi = GSD_RANGE_M
    if not lo <= float(gsd) <= hi:
        raise OptionError(f"gsd must be within {lo:g}–{hi:g} m/px, got {gsd}")
    opts = options or SynthOptions()
    report(progress, 0, 3, "reading roads")
    inputs = scene_inputs(road_model_or_path, bbox=bbox)
    report(progress, 1, 3, "laying out scene")
    geom = build_scene(inputs, seed=seed, options=opts)
    T, W, H = _grid(inputs.extent, float(gsd))
    if W * H > 400_000_000:
        raise EmptyAreaError(f"{W}x{H} px is too large to render in memory; use a smaller --bbox or a larger --gsd")
    cam = draw_camera(rng_for(seed, "camera_scene"), opts, gsd=float(gsd))
    image = np.zeros((H, W, 3), np.uint8)
    pad = int(math.ceil(3 * cam.blur_sigma_px)) + 2
    tiles = [(r, c) for r in range(0, H, _TILE) for c in range(0, W, _TILE)]
    for k, (r, c) in enumerate(tiles):
        h, w = min(_TILE, H - r), min(_TILE, W - c)
        Tt = T @ Affine.translation(c - pad, r - pad)
        win = render_window(geom, Tt, w + 2 * pad, h + 2 * pad, grain_seed=seed * 7919 + k)
        noise_rng = rng_for(seed, "tile_noise", k)
        tile_cam = CameraParams(**{**cam.to_dict(), "jpeg_quality": cam.jpeg_quality})
        image[r:r + h, c:c + w] = apply_camera(win.image, tile_cam, noise_rng, crop=(pad, pad, h, w))
        report(progress, k + 1, len(tiles) + 1, "painting tiles")
    rows = crossing_records(geom, T, W, H)
    crossings = gpd.GeoDataFrame(rows, geometry="geometry", crs=geom.crs) if rows else _empty_crossings(geom.crs)
    negatives = negatives_frame(geom, T, W, H)
    lonlat = Transformer.from_crs(geom.crs, 4326, always_xy=True)
    ex = (T.c, T.f + T.e * H, T.c + T.a * W, T.f)
    lo, la = lonlat.transform([ex[0], ex[2]], [ex[1], ex[3]])
    metadata = {
        "seed": int(seed), "gsd": float(gsd), "width": W, "height": H,
        "sun_azimuth_deg": geom.sun_azimuth_deg, "sun_elevation_deg": geom.sun_elevation_deg,
        "crs": geom.crs.to_string(), "crs_wkt": geom.crs.to_wkt(),
        "bbox_wgs84": [float(lo[0]), float(la[0]), float(lo[1]), float(la[1])],
        "extent": [float(v) for v in ex], "version": SYNTH_VERSION,
        "source": Path(str(geom.source)).name, "options": opts.to_dict(), "camera": cam.to_dict(),
        "n_crossings": len(crossings), "n_negatives": len(negatives),
    }
    report(progress, 3, 3, "done")
    return Scene(image=image, transform=T, crs=geom.crs, crossings=crossings, negatives=negatives,
                 metadata=metadata, geometry=geom)


def _empty_crossings(crs) -> gpd.GeoDataFrame:
    cols = ["crossing_id", "osm_id", "crossing_bearing_deg", "stripe_bearing_deg", "stripe_count", "stripe_width_m",
            "gap_m", "stripe_length_m", "style", "visible_fraction", "shadow_fraction", "faded_fraction",
            "occluded_fraction", "skew_deg"]
    return gpd.GeoDataFrame({c: [] for c in cols}, geometry=gpd.GeoSeries([], crs=crs), crs=crs)


def negatives_frame(geom: SceneGeometry, transform: Affine, width: int, height: int) -> gpd.GeoDataFrame:
    """Hard negatives inside the grid as a GeoDataFrame (``kind``, ``yolo_class``, polygon)."""
    frame = _frame(transform, width, height)
    rows: list[dict[str, Any]] = []
    for n in geom.negatives:
        g = n["geometry"]
        if g is None or g.is_empty or not g.intersects(frame):
            continue
        if g.geom_type not in ("Polygon", "MultiPolygon"):
            g = g.buffer(0.05)
        yc = n.get("yolo_class")
        rows.append({"negative_id": len(rows), "kind": n["kind"], "yolo_class": int(yc) if yc is not None else 0,
                     "geometry": g})
    if not rows:
        return gpd.GeoDataFrame({"negative_id": [], "kind": [], "yolo_class": []},
                                geometry=gpd.GeoSeries([], crs=geom.crs), crs=geom.crs)
    gdf = gpd.GeoDataFrame(rows, geometry="geometry", crs=geom.crs)
    from shapely.geometry import MultiPolygon

    gdf["geometry"] = [g if g.geom_type == "MultiPolygon" else MultiPolygon([g]) for g in gdf.geometry]
    return gdf


def write_scene(
    scene: Scene,
    ortho_path: str | os.PathLike,
    labels_path: str | os.PathLike,
    *,
    compress: str = "jpeg",
    quality: int = 90,
    overwrite: bool = False,
) -> tuple[Path, Path]:
    """Write the orthophoto (tiled COG with overviews) and the labels GeoPackage, atomically.

    Parameters
    ----------
    scene : Scene
    ortho_path : path
        Output ``.tif``.
    labels_path : path
        Output ``.gpkg`` with layers ``crossings`` (Polygon), ``negatives`` (MultiPolygon) and the
        attribute table ``scene`` (one row of metadata).
    compress : str
        GeoTIFF compression (``"jpeg"`` is JPEG-in-TIFF, YCbCr; ``"deflate"`` is lossless).
    quality : int
        JPEG quality.
    overwrite : bool
        Replace existing outputs.
    """
    from zebra_gis.export.atomic import check_output_path, same_file, write_both
    from zebra_gis.export.gpkg import library_versions, write_geopackage
    from zebra_gis.imagery.geotiff import write_geotiff

    ortho_path, labels_path = Path(ortho_path), Path(labels_path)
    check_output_path(ortho_path, overwrite=overwrite, option="the orthophoto", regular_file=True)
    check_output_path(labels_path, overwrite=overwrite, option="the labels GeoPackage", regular_file=True)
    if same_file(ortho_path, labels_path):
        raise OptionError(f"the orthophoto and the labels need two paths, got {ortho_path} twice; "
                          "give the labels a .gpkg path of their own")
    md = scene.metadata
    tags = {"ZEBRA_GIS_SYNTH": SYNTH_VERSION, "SEED": str(md["seed"]), "GSD": str(md["gsd"]),
            "SUN_AZIMUTH": f"{md['sun_azimuth_deg']:.2f}", "SUN_ELEVATION": f"{md['sun_elevation_deg']:.2f}",
            "SOURCE": "synthetic orthophoto rendered from OpenStreetMap data (ODbL, © OpenStreetMap contributors)",
            "TIFFTAG_COPYRIGHT": "synthetic render (zebra_gis synth) of OpenStreetMap data, © OpenStreetMap contributors"}
    table = {k: (v if isinstance(v, (int, float, str)) else __import__("json").dumps(v)) for k, v in md.items()}
    scene_df = pd.DataFrame([table])

    def ortho() -> Path:
        try:
            return write_geotiff(ortho_path, scene.image, scene.transform, scene.crs, cog=True, overviews=True,
                                 compress=compress, quality=quality, tags=tags, overwrite=overwrite)
        except OutputExistsError:  # created by another run meanwhile: its own message
            raise
        except OSError as exc:
            raise OutputError(f"cannot write {ortho_path}: {exc}; check the folder is writable") from None

    def labels(tmp: Path) -> None:
        write_geopackage(tmp, {"crossings": scene.crossings, "negatives": scene.negatives, "scene": scene_df},
                         run_info={"tool": "zebra_gis.synth", "version": SYNTH_VERSION, "seed": md["seed"],
                                   **{f"version.{k}": v for k, v in library_versions().items()}},
                         overwrite=True, geometry_types={"crossings": "Polygon", "negatives": "MultiPolygon"},
                         styles={"crossings": None, "negatives": None})

    # both outputs or neither: the labels beside their target, the ortho (atomically), then the labels moved
    write_both(ortho_path, ortho, labels_path, labels, what="the labels", overwrite=overwrite)
    return ortho_path, labels_path
