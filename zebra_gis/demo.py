"""``zebra-gis demo``: the whole pipeline on the embedded sample data, scored against its truth.

The sample (``sample_data/``) is a real OSM clip of central Paris (ODbL, © OpenStreetMap
contributors) and a synthetic 0.10 m/px orthophoto rendered from it by
``sample_data/make_sample.py``, with the exact painted crossings as labels. When the orthophoto
is missing (e.g. a trimmed checkout) it is rendered again, deterministically, on first use.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

import geopandas as gpd
import pyogrio

from zebra_gis.errors import InputFileNotFoundError
from zebra_gis.progress import ProgressCallback

log = logging.getLogger(__name__)

__all__ = ["sample_paths", "run_demo", "score_on_labels"]


def sample_dir() -> Path:
    """The sample data folder: ``$ZEBRA_GIS_SAMPLE_DATA`` if set, else ``sample_data/`` of the
    source checkout the package runs from, else the copy an installed wheel carries
    (``zebra_gis/sample_data``, see ``setup.py``)."""
    env = os.environ.get("ZEBRA_GIS_SAMPLE_DATA")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    checkout = here.parent / "sample_data"
    if (checkout / "paris_sample.osm.bz2").exists():
        return checkout
    return here / "sample_data"


def sample_paths() -> dict[str, Path]:
    """Paths of the sample OSM clip, orthophoto and labels (rendering the ortho if missing)."""
    d = sample_dir()
    osm = d / "paris_sample.osm.bz2"
    ortho = d / "paris_sample_ortho.tif"
    labels = d / "paris_sample_labels.gpkg"
    if not osm.exists():
        raise InputFileNotFoundError(
            f"sample data not found in {d}; reinstall zebra_gis from a wheel or a source checkout (both carry "
            "it), or set ZEBRA_GIS_SAMPLE_DATA to a copy of the repository's sample_data folder"
        )
    if not ortho.exists() or not labels.exists():
        log.warning("sample orthophoto missing: rendering it (deterministic, about a minute)")
        from zebra_gis.synth.sample import make_sample

        make_sample(d)
    return {"osm": osm, "ortho": ortho, "labels": labels}


def run_demo(out: str | os.PathLike = "demo.gpkg", *, mode: str = "corridors",
             progress: ProgressCallback | None = None) -> str:
    """Run :func:`zebra_gis.detect_crossings` on the sample and return a printable summary.

    The output GeoPackage is replaced if it exists (it is the demo's own file).

    Parameters
    ----------
    out : str or os.PathLike, optional
        The output ``.gpkg`` (:func:`zebra_gis.pipeline.write_result`); it may not be one of the
        sample's own files.
    mode : {"corridors", "intersections"}, keyword-only
        Where chips are placed (see :func:`zebra_gis.detect_crossings`); ``corridors`` also finds
        mid-block crossings.
    progress : ProgressCallback, optional, keyword-only
        Progress / cancellation callback (:mod:`zebra_gis.progress`).

    Returns
    -------
    str
        A few lines: chips, detections, verified, new vs OSM, block links, precision / recall / F1
        of the verified footprints against the sample's truth, centre and bearing errors (the
        largest apart where the walking direction was checked against the painted band and
        where it was not: ``band_measured``), time.

    Raises
    ------
    InputFileNotFoundError
        The sample data is not found (:func:`sample_paths`).
    OutputError
        ``out`` is a folder, a device or pipe, has another format's extension (``.shp``, ``.tif``...),
        lies in a missing or unwritable folder, or is one of the sample's files.
    """
    from zebra_gis.export.atomic import check_output_path
    from zebra_gis.pipeline import FOOTPRINT_DIFF_FLAG_DEG, detect_crossings, write_result

    t0 = time.perf_counter()
    p = sample_paths()
    # the labels are read after the output is written: naming them as the output would score a
    # detection file against itself (and destroy the sample's ground truth)
    check_output_path(out, overwrite=True, option="the demo output", regular_file=True, suffixes=(".gpkg",),
                      inputs=[("the sample's ground truth", p["labels"]), ("the sample OSM file", p["osm"]),
                              ("the sample orthophoto", p["ortho"])])
    res = detect_crossings(osm=p["osm"], imagery=p["ortho"], mode=mode, progress=progress)
    write_result(res, out, overwrite=True)
    c = res.layers["crossings"]
    sc = score_on_labels(res, p["labels"])
    dt = time.perf_counter() - t0
    lines = [
        f"zebra-gis demo ({mode}) on {p['osm'].name} + {p['ortho'].name}",
        f"  chips: {res.stats['chips']}  detections: {len(c)}  verified: {int(c['verified'].sum())}  "
        f"new vs OSM: {res.stats['new']}  block links: {res.stats['links']}",
        f"  ground truth: {sc['n_truth']} crossings scored ({sc['n_dont_care']} showing under 20 % of their paint: "
        f"don't care); verified detections: precision {sc['precision']:.3f}, "
        f"recall {sc['recall']:.3f}, F1 {sc['f1']:.3f}",
        f"  centre error median {sc['center_err_median_m']:.2f} m; bearing error median "
        f"{sc['bearing_err_median_deg']:.2f} deg, max {sc['bearing_err_max_deg']:.2f} deg",
        f"  bearing checked against the painted band on {sc['n_band_measured']}: max "
        f"{sc['bearing_err_max_band_measured_deg']:.2f} deg; unchecked on {sc['n_band_not_measured']} "
        f"(band_measured false): max {sc['bearing_err_max_band_not_measured_deg']:.2f} deg; of these "
        f"{sc['n_band_not_measured_flagged']} flagged (footprint_diff_deg > {FOOTPRINT_DIFF_FLAG_DEG:g}), "
        f"the others max {sc['bearing_err_max_band_not_measured_unflagged_deg']:.2f} deg",
        f"  wrote {out} in {dt:.1f} s",
    ]
    return "\n".join(lines)


def score_on_labels(res: Any, labels: str | os.PathLike[str], *, min_visible: float = 0.2) -> dict[str, Any]:
    """Score a pipeline result's verified footprints against a labels GeoPackage as
    ``zebra-gis evaluate --detections OUT --truth LABELS`` scores the written output: the
    labels' render extent (``scene`` layer) scales each truth's visible share, and truth showing
    under 20 % of its paint is don't care (:func:`zebra_gis.verification_report.score_against_truth`).

    Parameters
    ----------
    res : zebra_gis.pipeline.DetectionResult
        The result of :func:`zebra_gis.pipeline.detect_crossings`.
    labels : path
        A ``zebra-gis synth --labels`` GeoPackage (layer ``crossings``).
    min_visible : float, keyword-only
        Truth showing less of its paint is don't care: 0.2, as ``zebra-gis evaluate
        --min-visible``.

    Returns
    -------
    dict
        The figures of :func:`~zebra_gis.verification_report.score_against_truth`, with the
        largest bearing error apart for ``band_measured`` detections and the others.
    """
    from zebra_gis.verification_report import scene_extent, score_against_truth

    truth = pyogrio.read_dataframe(labels, layer="crossings")
    truth = gpd.GeoDataFrame(truth, geometry="geometry", crs=truth.crs)
    c = res.layers["crossings"]
    fp = res.layers["crossing_footprints"]  # (with footprint_diff_deg; band_measured is the crossings')
    fp = fp.merge(c[["crossing_id", "band_measured"]], on="crossing_id", how="left")
    ext = scene_extent(labels)
    extent = gpd.GeoSeries([ext], crs=truth.crs).to_crs(res.crs).iloc[0] if ext is not None else None
    return score_against_truth(fp, truth, crs=res.crs, min_visible=float(min_visible), extent=extent)
