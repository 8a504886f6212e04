"""Synthetic training patches for the detector/classifier, rendered with :mod:`zebra_gis.synth`.

Like :func:`zebra_gis.synth.patches.write_training_patches` (same folder format: ``images/``,
``labels/`` YOLO-seg, ``orientation.json``), but the scene is laid out only inside a bbox (cheap
on 2 cores) and a share of the patches is centred on *hard negatives* of the scene (stop lines,
hatching, bicycle crossings, arrows, parking bays, striped roofs, railing shadows), which the
verification classifier needs to see.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from zebra_gis.errors import OptionError
from zebra_gis.export.gpkg import library_versions
from zebra_gis.progress import ProgressCallback, report

__all__ = ["render_patch_set", "HARD_NEGATIVE_KINDS"]

log = logging.getLogger(__name__)

HARD_NEGATIVE_KINDS = ("stop_line", "hatched", "bicycle_crossing", "arrow", "parking_bay", "striped_roof",
                       "railing_shadow")


def render_patch_set(osm: str | os.PathLike, out: str | os.PathLike, *, n: int, bbox=None, gsd: float = 0.2,
                     size: int = 256, seed: int = 0, crossing_share: float = 0.55, negative_share: float = 0.3,
                     jpeg_quality: int = 90, options=None,
                     negative_kinds: tuple[str, ...] | list[str] = HARD_NEGATIVE_KINDS,
                     balance_negative_kinds: bool = False,
                     progress: ProgressCallback | None = None) -> dict:
    """Render ``n`` patches of the OSM area ``bbox`` into ``out`` (YOLO-seg folder).

    ``crossing_share`` of the patches are centred near a crossing (σ 8 m), ``negative_share`` near
    a hard negative (σ 3 m), the rest on random road points. ``options`` (a
    :class:`zebra_gis.synth.options.SynthOptions`, default: the renderer's defaults) sets the
    degradations, e.g. ``SynthOptions(wear_share=0.6, vehicle_on_crossing_share=0.4)`` for a
    heavily degraded set. ``negative_kinds`` (a subset of :data:`HARD_NEGATIVE_KINDS`) are the
    hard negatives the patches may be centred on; with ``balance_negative_kinds`` a kind is drawn
    first, uniformly among those present in the area, then one of its instances (by default an
    instance is drawn, so common kinds such as stop lines dominate). Returns a summary dict.

    Each patch is rotated by a random angle (0–360°). Labels are YOLO-seg with class 2 = pedestrian
    crossing and 1 = bicycle crossing, as ``synth-patches`` writes them; ``orientation.json``
    records the settings and, per patch, its ``kind`` (``crossing``, ``negative:<kind>``, ``road``
    or ``random``), the ``target_xy`` it was centred near (world coordinates of the scene CRS) and
    its ``transform``. Unlike ``synth-patches``
    (:func:`zebra_gis.synth.patches.write_training_patches`, defaults 0.10 m/px and 512 px) the
    defaults here are 0.2 m/px and 256 px, the shipped training sets'.

    Parameters
    ----------
    osm : path
        OSM extract (``.osm``, ``.osm.bz2``, ``.osm.pbf``) or a road model
        (:func:`zebra_gis.synth.inputs.scene_inputs`).
    out : path
        Output folder; ``images/`` (JPEG) and ``labels/`` are created in it, and ``orientation.json``
        is removed at the start and written last (it marks a finished set). Patches ``p000000`` …
        of an earlier set are overwritten, those beyond ``n`` are left.
    n : int, keyword-only
        Number of patches.
    bbox : tuple of float, optional, keyword-only
        ``(W, S, E, N)`` in degrees: the area laid out and rendered; None = the whole extract.
    gsd : float, keyword-only
        Metres per pixel of the patches.
    size : int, keyword-only
        Patch side (pixels).
    seed : int, keyword-only
        Seed of the scene layout and of the patch centres and angles (same seed → same set).
    crossing_share : float, keyword-only
        Share of the patches centred near a crossing of the area (σ 8 m).
    negative_share : float, keyword-only
        Share centred near a hard negative (σ 3 m); the rest are centred near random road points
        (σ 6 m), or anywhere in the extent when there are none. A share whose targets are missing
        from the area falls to the next.
    jpeg_quality : int, keyword-only
        Quality of the written JPEG files.
    options : zebra_gis.synth.options.SynthOptions, optional, keyword-only
        Degradations and scene settings of the renderer; None = its defaults.
    negative_kinds : tuple of str, keyword-only
        The hard-negative kinds patches may be centred on, a non-empty subset of
        :data:`HARD_NEGATIVE_KINDS` (default all).
    balance_negative_kinds : bool, keyword-only
        Draw a kind first, then an instance of it (see above).
    progress : ProgressCallback, optional, keyword-only
        Called with the patches rendered and ``n``.

    Returns
    -------
    dict
        ``patches``, ``pedestrian_labels`` (class-2 labels written), ``layout_s`` and ``total_s``
        (seconds), ``crossings_in_scene`` (crossings with their centre in the scene extent) and
        ``hard_negatives`` (instances of ``negative_kinds`` in the scene).

    Raises
    ------
    OptionError
        If ``negative_kinds`` is empty or names a kind not in :data:`HARD_NEGATIVE_KINDS`.
    InputFileNotFoundError
        If ``osm`` does not exist.
    """
    unknown = sorted(set(negative_kinds) - set(HARD_NEGATIVE_KINDS))
    if unknown or not negative_kinds:
        raise OptionError(f"negative_kinds must be a non-empty subset of {', '.join(HARD_NEGATIVE_KINDS)}; "
                          f"got {list(negative_kinds)}")
    from zebra_gis.synth.inputs import scene_inputs
    from zebra_gis.synth.patches import _yolo_lines, render_patch
    from zebra_gis.synth.scene import build_scene

    t0 = time.perf_counter()
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    geom = build_scene(scene_inputs(osm, bbox=bbox), seed=seed, options=options)
    t_layout = time.perf_counter() - t0
    rng = np.random.default_rng([seed, 12345])
    ex = geom.extent
    inside = [c for c in geom.crossings if ex[0] <= c.center[0] <= ex[2] and ex[1] <= c.center[1] <= ex[3]]
    negs = [g for g in geom.negatives if g["kind"] in negative_kinds]
    by_kind: dict[str, list] = {}
    for g in negs:
        by_kind.setdefault(g["kind"], []).append(g)
    kinds = sorted(by_kind)
    meta: dict[str, Any] = {"format": "zebra_gis synthetic patches v1", "size": size, "gsd": gsd, "seed": seed,
            "source": str(osm), "bbox": list(bbox) if bbox else None, "crs": geom.crs.to_string(),
            "options": geom.options.to_dict(), "library_versions": library_versions(),
            "negative_kinds": list(negative_kinds), "balance_negative_kinds": bool(balance_negative_kinds),
            "negatives_available": {k: len(v) for k, v in sorted(by_kind.items())},
            "images": {}}
    n_ped = 0
    (out / "orientation.json").unlink(missing_ok=True)  # written last: marks a finished set
    for i in range(n):
        r = rng.random()
        if r < crossing_share and inside:
            c = inside[int(rng.integers(len(inside)))].center
            ctr, kind, target = (c[0] + rng.normal(0, 8.0), c[1] + rng.normal(0, 8.0)), "crossing", c
        elif r < crossing_share + negative_share and negs:
            if balance_negative_kinds:
                pool = by_kind[kinds[int(rng.integers(len(kinds)))]]
                g = pool[int(rng.integers(len(pool)))]
            else:
                g = negs[int(rng.integers(len(negs)))]
            c = g["geometry"].centroid
            ctr, kind, target = ((c.x + rng.normal(0, 3.0), c.y + rng.normal(0, 3.0)), f"negative:{g['kind']}",
                                 (c.x, c.y))
        elif len(geom.road_points):
            p = geom.road_points[int(rng.integers(len(geom.road_points)))]
            ctr, kind, target = (p[0] + rng.normal(0, 6.0), p[1] + rng.normal(0, 6.0)), "road", None
        else:
            ctr, kind, target = (rng.uniform(ex[0], ex[2]), rng.uniform(ex[1], ex[3])), "random", None
        p = render_patch(geom, ctr, float(rng.uniform(0, 360)), size=size, gsd=gsd, index=i)
        name = f"p{i:06d}"
        ok, buf = cv2.imencode(".jpg", p.image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        (out / "images" / f"{name}.jpg").write_bytes(buf.tobytes())
        lines = _yolo_lines(p.labels, size)
        (out / "labels" / f"{name}.txt").write_text("\n".join(lines) + ("\n" if lines else ""))
        n_ped += sum(1 for cl, _ in p.labels if cl == 2)
        info = dict(p.info)
        info["kind"] = kind
        if target is not None:  # the crossing / hard negative the patch was centred near (world x, y)
            info["target_xy"] = [float(target[0]), float(target[1])]
        info["transform"] = list(p.transform)[:6]
        meta["images"][name] = info
        report(progress, i + 1, n, "rendering patches")
    tmp = out / ".orientation.json.tmp"
    tmp.write_text(json.dumps(meta))
    os.replace(tmp, out / "orientation.json")
    s = {"patches": n, "pedestrian_labels": n_ped, "layout_s": round(t_layout, 1),
         "total_s": round(time.perf_counter() - t0, 1), "crossings_in_scene": len(inside), "hard_negatives": len(negs)}
    log.info("%s: %s", out, s)
    return s
