"""Training patches: locally rendered, randomly rotated windows with YOLO-seg labels.

:func:`write_training_patches` lays out a synthetic city from a real OSM file once (a few scene
variants, each with its own sun, palette, vehicles and trees), then renders only each patch's window
in a rotated pixel grid, so orientations cover [0, 180) without resampling. Output::

    DIR/images/p000000.jpg
    DIR/labels/p000000.txt      # YOLO segmentation: "class x1 y1 x2 y2 ...", normalised to [0, 1]
    DIR/orientation.json        # per image, per crossing: exact angles (image frame) and pixels

Classes follow ``/work/shared/data/poznan2023``: 2 = pedestrian (zebra) crossing, 1 = bicycle crossing.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from affine import Affine
from shapely.geometry import Polygon, box

from zebra_gis.errors import EmptyAreaError, OptionError, OutputError, OutputExistsError
from zebra_gis.export.atomic import write_atomically
from zebra_gis.export.gpkg import library_versions
from zebra_gis.geo import largest_polygon
from zebra_gis.progress import ProgressCallback, report
from zebra_gis.synth.degrade import apply_camera, draw_camera
from zebra_gis.synth.inputs import scene_inputs
from zebra_gis.synth.options import GSD_RANGE_M, SynthOptions
from zebra_gis.synth.paint import render_window
from zebra_gis.synth.scene import SceneGeometry, build_scene, rng_for

__all__ = ["write_training_patches", "render_patch", "Patch", "patch_transform", "image_angle_deg",
           "CLASS_PEDESTRIAN", "CLASS_BICYCLE"]

log = logging.getLogger(__name__)

CLASS_PEDESTRIAN = 2
CLASS_BICYCLE = 1
_MIN_VISIBLE = 0.2  # crossings less visible than this in a patch get no YOLO label


def patch_transform(center: tuple[float, float], rotation_deg: float, size: int, gsd: float) -> Affine:
    """Pixel → world transform of a ``size``² patch centred on ``center`` whose image-up points
    along grid bearing ``rotation_deg`` (clockwise from grid north).

    Parameters
    ----------
    center : (float, float)
        Patch centre ``(x, y)`` in the scene's metric CRS.
    rotation_deg : float
        Grid bearing of image-up, degrees clockwise from grid north (0: north-up).
    size : int
        Patch side in pixels.
    gsd : float
        Metres per pixel.

    Returns
    -------
    affine.Affine
        Pixel -> world transform; pixel ``(size / 2, size / 2)`` maps to ``center``.
    """
    th = math.radians(rotation_deg)
    c, s = math.cos(th), math.sin(th)
    a, b, d, e = gsd * c, -gsd * s, -gsd * s, -gsd * c
    half = size / 2.0
    ox = center[0] - (a * half + b * half)
    oy = center[1] - (d * half + e * half)
    return Affine(a, b, ox, d, e, oy)


def image_angle_deg(transform: Affine, v: tuple[float, float]) -> float:
    """Image-frame angle (clockwise from image-up, [0, 180)) of world direction ``v``.

    Parameters
    ----------
    transform : affine.Affine
        Pixel -> world transform of the image (e.g. :func:`patch_transform`).
    v : (float, float)
        Direction ``(dx, dy)`` in world (grid) coordinates; its length does not matter.

    Returns
    -------
    float
        Degrees, modulo 180 (``v`` and ``-v`` give the same angle).
    """
    inv = ~transform
    dc = inv.a * v[0] + inv.b * v[1]
    dr = inv.d * v[0] + inv.e * v[1]
    return math.degrees(math.atan2(dc, -dr)) % 180.0


@dataclass
class Patch:
    """One rendered training patch."""

    image: np.ndarray  # uint8 (S, S, 3) RGB
    transform: Affine
    labels: list[tuple[int, np.ndarray]]  # (class, polygon px (N, 2)) clipped to the image
    info: dict


def _fractions(m: dict) -> dict:
    st = m["stripes"]
    area = float(st.sum())
    if area <= 0:
        return {"visible_fraction": 0.0, "shadow_fraction": 0.0, "faded_fraction": 0.0,
                "occluded_fraction": 0.0, "stripe_area_px": 0.0}
    occ = m["occlusion"] > 0.5
    faded = m["wear"] > 0.5
    shadow = m["shadow"] > 0.5
    return {
        "visible_fraction": float((st * (~occ & ~faded)).sum() / area),
        "shadow_fraction": float((st * (shadow & ~occ)).sum() / area),
        "faded_fraction": float((st * faded).sum() / area),
        "occluded_fraction": float((st * occ).sum() / area),
        "stripe_area_px": area,
    }


def render_patch(geom: SceneGeometry, center: tuple[float, float], rotation_deg: float, *, size: int = 512,
                 gsd: float = 0.1, index: int = 0, camera: bool = True) -> Patch:
    """Render one patch of ``geom`` with labels (see module docstring).

    Parameters
    ----------
    geom : SceneGeometry
    center : tuple of float
        Patch centre in ``geom.crs``.
    rotation_deg : float
        Grid bearing of image-up.
    size : int
        Patch side in pixels.
    gsd : float
        Metres per pixel.
    index : int
        Patch number (seeds its grain, noise and camera degradations).
    camera : bool
        Apply camera degradations (colour cast, blur, noise, JPEG) as ``geom.options`` allow.
    """
    pad = 6
    T = patch_transform(center, rotation_deg, size + 2 * pad, gsd)
    r = render_window(geom, T, size + 2 * pad, size + 2 * pad, grain_seed=geom.seed * 1_000_003 + index)
    g = rng_for(geom.seed, "camera", index)
    cam = draw_camera(g, geom.options if camera else geom.options.without("color_cast", "blur", "noise", "jpeg"),
                      gsd=gsd)
    img = apply_camera(r.image, cam, g, crop=(pad, pad, size, size))
    Tp = T @ Affine.translation(pad, pad)
    frame = box(0, 0, size, size)
    labels: list[tuple[int, np.ndarray]] = []
    crossings = []
    for cid, m in r.crossing_masks.items():
        cs = geom.crossings[cid]
        fp = _to_px(Tp, cs.footprint())
        fpoly = Polygon(fp)
        clipped = fpoly.intersection(frame)
        if clipped.is_empty:
            continue
        # fractions inside this patch only
        sub = {k: v for k, v in m.items() if k in ("stripes", "occlusion", "wear", "shadow")}
        r0, c0 = m["r0"] - pad, m["c0"] - pad
        h, w = sub["stripes"].shape
        rr0, cc0 = max(0, -r0), max(0, -c0)
        rr1, cc1 = min(h, size - r0), min(w, size - c0)
        if rr1 <= rr0 or cc1 <= cc0:
            continue
        fr = _fractions({k: v[rr0:rr1, cc0:cc1] for k, v in sub.items()})
        inside = clipped.area / max(fpoly.area, 1e-9)
        labelled = fr["visible_fraction"] >= _MIN_VISIBLE and (inside >= 0.25 or clipped.area >= 400)
        poly = largest_polygon(clipped)
        if labelled and poly is not None:
            labels.append((CLASS_PEDESTRIAN, np.asarray(poly.exterior.coords)[:-1]))
        crossings.append({
            "crossing_id": int(cid), "osm_id": int(cs.osm_id), "class": CLASS_PEDESTRIAN,
            "labelled": bool(labelled and poly is not None),
            "stripe_angle_deg": image_angle_deg(Tp, cs.u),
            "crossing_angle_deg": image_angle_deg(Tp, cs.d),
            "skew_deg": float(cs.skew_deg), "stripe_count": int(cs.stripe_count),
            "stripe_width_px": cs.stripe_width_m / gsd, "gap_px": cs.gap_m / gsd,
            "stripe_length_px": cs.stripe_length_m / gsd,
            "footprint_px": np.round(fp, 3).tolist(), "inside_fraction": float(inside),
            "style": cs.style, "degradations": list(cs.degradations), **fr,
        })
    bikes = []
    wb = _world_box(Tp, size)
    for neg in geom.negatives:
        if neg.get("yolo_class") != CLASS_BICYCLE:
            continue
        if not neg["geometry"].intersects(wb):
            continue
        pts = _to_px(Tp, np.asarray(neg["geometry"].exterior.coords)[:-1])
        cl = Polygon(pts).intersection(frame)
        poly = largest_polygon(cl)
        if poly is None or poly.area < 100:
            continue
        labels.append((CLASS_BICYCLE, np.asarray(poly.exterior.coords)[:-1]))
        bikes.append({"class": CLASS_BICYCLE, "polygon_px": np.round(pts, 3).tolist()})
    negs = sorted({n["kind"] for n in geom.negatives if n["geometry"].intersects(wb)})
    info = {"rotation_deg": float(rotation_deg), "center": [float(center[0]), float(center[1])],
            "gsd": gsd, "size": size, "crossings": crossings, "bicycle_crossings": bikes,
            "negative_kinds": negs, "camera": cam.to_dict(), "sun_azimuth_deg": geom.sun_azimuth_deg,
            "sun_elevation_deg": geom.sun_elevation_deg}
    return Patch(image=img, transform=Tp, labels=labels, info=info)


def _to_px(T: Affine, ring: np.ndarray) -> np.ndarray:
    inv = ~T
    return np.stack([inv.a * ring[:, 0] + inv.b * ring[:, 1] + inv.c,
                     inv.d * ring[:, 0] + inv.e * ring[:, 1] + inv.f], axis=1)


def _world_box(T: Affine, size: int) -> Polygon:
    return Polygon([T @ (0, 0), T @ (size, 0), T @ (size, size), T @ (0, size)])


def _yolo_lines(labels, size: int) -> list[str]:
    out = []
    for cls, pts in labels:
        q = np.clip(pts / float(size), 0.0, 1.0)
        out.append(f"{cls} " + " ".join(f"{v:.6f}" for v in q.reshape(-1)))
    return out


def _sample_centres(geom: SceneGeometry, n: int, rng: np.random.Generator) -> list[tuple[str, tuple[float, float]]]:
    ex = geom.extent
    inside = [c for c in geom.crossings if ex[0] <= c.center[0] <= ex[2] and ex[1] <= c.center[1] <= ex[3]]
    out = []
    for _ in range(n):
        r = rng.random()
        if r < 0.5 and inside:
            c = inside[int(rng.integers(len(inside)))]
            j = rng.normal(0, 9.0, 2)
            out.append(("crossing", (c.center[0] + j[0], c.center[1] + j[1])))
        elif r < 0.7 and len(geom.intersections):
            p = geom.intersections[int(rng.integers(len(geom.intersections)))]
            j = rng.normal(0, 6.0, 2)
            out.append(("intersection", (p[0] + j[0], p[1] + j[1])))
        elif len(geom.road_points):
            p = geom.road_points[int(rng.integers(len(geom.road_points)))]
            j = rng.normal(0, 8.0, 2)
            out.append(("road", (p[0] + j[0], p[1] + j[1])))
        else:
            out.append(("random", (rng.uniform(ex[0], ex[2]), rng.uniform(ex[1], ex[3]))))
    return out


def write_training_patches(
    osm_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    n: int,
    size: int = 512,
    gsd: float = 0.1,
    seed: int = 0,
    bbox: tuple[float, float, float, float] | None = None,
    options: SynthOptions | None = None,
    variants: int | None = None,
    jpeg_quality: int = 92,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
) -> dict[str, Any]:
    """Render ``n`` training patches from an OSM file into ``out_dir`` (YOLO-seg + orientation.json).

    Parameters
    ----------
    osm_path : path
        OSM extract (``.osm``, ``.osm.bz2``, ``.osm.pbf``) or a road model.
    out_dir : path
        Output folder; ``images/``, ``labels/`` and ``orientation.json`` are written in it.
    n : int
        Number of patches.
    size : int
        Patch side in pixels.
    gsd : float
        Metres per pixel (0.05–0.30).
    seed : int
        Seed of the whole set (same seed → identical files).
    bbox : tuple of float, optional
        ``(W, S, E, N)`` degrees to restrict the area.
    options : SynthOptions, optional
    variants : int, optional
        Number of scene layouts (sun, palette, trees, vehicles differ); default ``clamp(n // 400, 1, 6)``.
    jpeg_quality : int
        Quality of the written JPEG files.
    overwrite : bool
        Allow writing into a folder that already holds patches; the patches of the earlier set
        that this one does not replace (``pNNNNNN`` files beyond ``n``) are removed at the end.
    progress : ProgressCallback, optional

    Returns
    -------
    dict
        Summary: counts of patches, labelled crossings, bicycle crossings, seconds, patches/s.
    """
    if n < 1:
        raise OptionError("n must be >= 1")
    if not 64 <= int(size) <= 4096:
        raise OptionError(f"size must be 64..4096 px (the CLI's --size range), got {size}")
    lo, hi = GSD_RANGE_M
    if not lo <= float(gsd) <= hi:
        raise OptionError(f"gsd must be within {lo:g}–{hi:g} m/px, got {gsd}")
    out = Path(out_dir)
    if (out / "orientation.json").exists() and not overwrite:
        raise OutputExistsError(f"{out} already holds patches; pass overwrite=True (--overwrite) or another folder")
    try:
        (out / "images").mkdir(parents=True, exist_ok=True)
        (out / "labels").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {out}: {exc.strerror}; choose a writable folder") from None
    opts = options or SynthOptions()
    t0 = time.perf_counter()
    inputs = scene_inputs(osm_path, bbox=bbox)
    k = variants or int(np.clip(n // 400, 1, 6))
    geoms = []
    for v in range(k):
        report(progress, v, k + n, "laying out synthetic city")
        geoms.append(build_scene(inputs, seed=seed * 101 + v, options=opts))
    if not any(len(g.road_points) for g in geoms):
        raise EmptyAreaError("no carriageway inside the area; choose a bbox with roads")
    t_layout = time.perf_counter() - t0
    rng = rng_for(seed, "patch_sampling")
    centres = _sample_centres(geoms[0], n, rng)
    meta: dict[str, Any] = {"format": "zebra_gis synthetic patches v1", "size": size, "gsd": gsd, "seed": seed,
                            "crs": geoms[0].crs.to_string(), "source": str(osm_path),
                            "classes": {"1": "bicycle_crossing", "2": "pedestrian_crossing"},
                            "angle_convention": "degrees clockwise from image-up, [0, 180)",
                            "library_versions": library_versions(), "images": {}}
    n_ped = n_bike = 0
    t1 = time.perf_counter()
    # orientation.json marks a finished set: an earlier set's goes before this one's first patch, so a
    # run stopped half-way (an error, Ctrl-C) leaves no folder that passes for complete
    (out / "orientation.json").unlink(missing_ok=True)
    for i, (kind, c) in enumerate(centres):
        geom = geoms[i % k]
        rot = float(rng.uniform(0.0, 360.0))
        p = render_patch(geom, c, rot, size=size, gsd=gsd, index=i)
        name = f"p{i:06d}"
        img_path = out / "images" / f"{name}.jpg"
        ok, buf = cv2.imencode(".jpg", p.image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise OutputError(f"JPEG encoding failed for {name}; check disk space and retry")
        _atomic_write(img_path, buf.tobytes())
        lines = _yolo_lines(p.labels, size)
        _atomic_write(out / "labels" / f"{name}.txt", ("\n".join(lines) + ("\n" if lines else "")).encode())
        n_ped += sum(1 for cl, _ in p.labels if cl == CLASS_PEDESTRIAN)
        n_bike += sum(1 for cl, _ in p.labels if cl == CLASS_BICYCLE)
        p.info["kind"] = kind
        p.info["variant"] = i % k
        p.info["transform"] = list(p.transform)[:6]
        meta["images"][name] = p.info
        report(progress, k + i + 1, k + n, "rendering patches")
    secs = time.perf_counter() - t1
    _atomic_write(out / "orientation.json", json.dumps(meta, indent=1).encode())
    # patches of an earlier, larger run into the same folder (--overwrite) are not part of this set
    stale = [q for sub, ext in (("images", ".jpg"), ("labels", ".txt")) for q in (out / sub).glob(f"p*{ext}")
             if re.fullmatch(r"p\d{6}", q.stem) and q.stem not in meta["images"]]
    for q in stale:
        q.unlink(missing_ok=True)
    if stale:
        log.info("removed %d files of an earlier patch set in %s", len(stale), out)
    summary = {"patches": n, "pedestrian_labels": n_ped, "bicycle_labels": n_bike, "variants": k,
               "layout_s": round(t_layout, 2), "render_s": round(secs, 2),
               "patches_per_s": round(n / max(secs, 1e-9), 2), "out_dir": str(out)}
    log.info("wrote %s", summary)
    return summary


def _atomic_write(path: Path, data: bytes) -> None:
    write_atomically(path, lambda t: t.write_bytes(data), fix="check the folder is writable")
