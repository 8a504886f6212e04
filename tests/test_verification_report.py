"""Matching against truth and the Fig. 5-style sweep, on hand-made geometry (metres)."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
from shapely.geometry import LineString, Point, box

from zebra_gis.verification_report import (
    inside_fraction,
    match_to_truth,
    score_against_truth,
    verification_sweep,
    write_verification_report,
)

CRS = "EPSG:32631"
X0, Y0 = 450_000.0, 5_411_000.0


def _fp(cx, cy, w=4.0, h=8.0):
    return box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)


def test_greedy_one_to_one_by_score():
    truth = gpd.GeoDataFrame(geometry=[_fp(X0, Y0), _fp(X0 + 50, Y0)], crs=CRS)
    pred = gpd.GeoDataFrame(
        {"score": [0.5, 0.9, 0.8]},
        # two predictions on the first crossing (the higher score wins), one 1.2 m off the second
        geometry=[_fp(X0 + 0.5, Y0), _fp(X0, Y0 + 0.2), Point(X0 + 51.2, Y0)],
        crs=CRS,
    )
    m = match_to_truth(pred, truth)
    assert list(m) == [-1, 0, 1]
    far = gpd.GeoDataFrame({"score": [1.0]}, geometry=[Point(X0 + 52, Y0)], crs=CRS)
    assert list(match_to_truth(far, truth)) == [-1]  # 2 m > 1.5 m and IoU 0 (a point)


def test_score_against_truth_numbers():
    truth = gpd.GeoDataFrame(
        {"crossing_bearing_deg": [10.0, 100.0, 0.0]},
        geometry=[_fp(X0, Y0), _fp(X0 + 50, Y0), _fp(X0 + 100, Y0)],
        crs=CRS,
    )
    pred = gpd.GeoDataFrame(
        {"score": [0.9, 0.8, 0.7], "verified": [True, True, True], "crossing_bearing_deg": [11.0, 97.0, 0.0]},
        geometry=[_fp(X0 + 0.3, Y0), _fp(X0 + 50, Y0 + 0.4), _fp(X0 + 300, Y0)],
        crs=CRS,
    ).to_crs(4326)
    s = score_against_truth(pred, truth, crs=CRS)
    assert (s["tp"], s["fp"], s["fn"]) == (2, 1, 1)
    assert s["precision"] == pytest.approx(2 / 3) and s["recall"] == pytest.approx(2 / 3)
    assert s["center_err_median_m"] == pytest.approx(0.35, abs=1e-3)
    assert s["bearing_err_median_deg"] == pytest.approx(2.0) and s["bearing_err_max_deg"] == pytest.approx(3.0)
    assert "n_band_measured" not in s  # without the column, no split
    # with band_measured: the largest error apart for the checked walking directions and the others
    pred["band_measured"] = [False, True, True]
    s = score_against_truth(pred, truth, crs=CRS)
    assert (s["n_band_measured"], s["n_band_not_measured"]) == (1, 1)  # the unmatched one is not counted
    assert s["bearing_err_max_band_measured_deg"] == pytest.approx(3.0)
    assert s["bearing_err_max_band_not_measured_deg"] == pytest.approx(1.0)
    pred["band_measured"] = True
    s = score_against_truth(pred, truth, crs=CRS)
    assert s["n_band_not_measured"] == 0 and np.isnan(s["bearing_err_max_band_not_measured_deg"])
    assert "n_band_not_measured_flagged" not in s  # without footprint_diff_deg, no flag count


def test_score_counts_the_unmeasured_bearings_footprint_diff_flags():
    """Of the detections whose band was not measured, those ``footprint_diff_deg`` flags (over 5
    deg: likely off) are counted, and the largest error of the others is given apart: the demo's
    summary tells a user how far an unflagged unchecked bearing went."""
    truth = gpd.GeoDataFrame(
        {"crossing_bearing_deg": [10.0, 100.0, 0.0]},
        geometry=[_fp(X0, Y0), _fp(X0 + 50, Y0), _fp(X0 + 100, Y0)], crs=CRS)
    pred = gpd.GeoDataFrame(
        {"score": [0.9, 0.8, 0.7], "verified": [True] * 3, "crossing_bearing_deg": [40.0, 101.5, 0.5],
         "band_measured": [False, False, True], "footprint_diff_deg": [28.0, 1.0, 9.0]},
        geometry=[_fp(X0, Y0), _fp(X0 + 50, Y0), _fp(X0 + 100, Y0)], crs=CRS)
    s = score_against_truth(pred, truth, crs=CRS)
    assert (s["n_band_not_measured"], s["n_band_not_measured_flagged"]) == (2, 1)  # the measured one's 9 not counted
    assert s["bearing_err_max_band_not_measured_deg"] == pytest.approx(30.0)
    assert s["bearing_err_max_band_not_measured_unflagged_deg"] == pytest.approx(1.5)


def test_a_null_verified_is_not_verified():
    """A NULL ``verified`` (NaN) was True to ``astype(bool)``: the detection at X0 + 300 scored as a
    verified false positive (fp 1 where it is 0)."""
    truth = gpd.GeoDataFrame({"crossing_bearing_deg": [10.0]}, geometry=[_fp(X0, Y0)], crs=CRS)
    pred = gpd.GeoDataFrame({"score": [0.9, 0.7], "verified": [1.0, np.nan], "crossing_bearing_deg": [11.0, 0.0]},
                            geometry=[_fp(X0 + 0.3, Y0), _fp(X0 + 300, Y0)], crs=CRS)
    s = score_against_truth(pred, truth, crs=CRS)
    assert (s["tp"], s["fp"], s["fn"]) == (1, 0, 0)


def test_sweep_and_report(tmp_path):
    roads = gpd.GeoDataFrame(
        {"edge_id": [0], "width_m": [10.0], "bearing_deg": [90.0]},
        geometry=[LineString([(X0 - 200, Y0), (X0 + 200, Y0)])],
        crs=CRS,
    )
    blocks = gpd.GeoDataFrame(
        {"block_id": [1, 2]},
        geometry=[box(X0 - 200, Y0 + 5, X0 + 200, Y0 + 80), box(X0 - 200, Y0 - 80, X0 + 200, Y0 - 5)],
        crs=CRS,
    )
    truth = gpd.GeoDataFrame(geometry=[_fp(X0 - 100, Y0), _fp(X0, Y0)], crs=CRS)
    det = gpd.GeoDataFrame(
        {"score": [0.9, 0.9, 0.9], "cls_score": [0.95, 0.6, 0.3]},
        # two true crossings on the street; a false positive in a block (car park)
        geometry=[_fp(X0 - 100, Y0), _fp(X0, Y0), _fp(X0 + 100, Y0 + 40)],
        crs=CRS,
    )
    sw = verification_sweep(det, truth, blocks=blocks, roads=roads, cls_thresholds=[0.5, 0.7])
    none = sw[sw.method == "none"].iloc[0]
    assert none.precision == pytest.approx(2 / 3) and none.recall == pytest.approx(1.0)
    c = sw[(sw.method == "classifier")].set_index("threshold")
    assert c.loc[0.5, "precision"] == pytest.approx(1.0) and c.loc[0.5, "recall"] == pytest.approx(1.0)
    assert c.loc[0.7, "recall"] == pytest.approx(0.5)
    loc = sw[(sw.method == "location") & (sw.threshold == 1.0)].iloc[0]
    assert loc.precision == pytest.approx(1.0) and loc.recall == pytest.approx(1.0)
    # 2.5 m radius (clamped to 4 m) does not reach kerbs 5 m away: the paper's rule accepts none;
    # the walk across the carriageway reaches them (the two on the street), not the car park
    tiny = sw[(sw.method == "location_paper") & (sw.threshold == 0.25)].iloc[0]
    assert tiny.accepted == 0
    tiny = sw[(sw.method == "location") & (sw.threshold == 0.25)].iloc[0]
    assert (tiny.accepted, tiny.tp) == (2, 2)
    files = write_verification_report(sw, tmp_path, title="test")
    back = pd.read_csv(files["csv"])
    assert len(back) == len(sw) and set(back.method) == {"none", "classifier", "location", "location_paper", "both"}
    assert files["png"].stat().st_size > 10_000
    assert np.all(np.isfinite(back.recall))


def test_sweep_knows_the_edge_of_the_data():
    """A street along the edge of the data (block north, the edge 1 m south of its centre line):
    its crossing passes the location rows with the run's data extent (``data_edge``), not without."""
    import shapely

    roads = gpd.GeoDataFrame({"edge_id": [0], "width_m": [10.0], "bearing_deg": [90.0]},
                             geometry=[LineString([(X0 - 200, Y0), (X0 + 200, Y0)])], crs=CRS)
    blocks = gpd.GeoDataFrame({"block_id": [1]}, geometry=[box(X0 - 200, Y0 + 5, X0 + 200, Y0 + 80)], crs=CRS)
    truth = gpd.GeoDataFrame(geometry=[_fp(X0, Y0)], crs=CRS)
    det = gpd.GeoDataFrame({"score": [0.9], "cls_score": [0.95]}, geometry=[_fp(X0, Y0)], crs=CRS)
    edge = shapely.box(X0 - 200, Y0 - 1, X0 + 200, Y0 + 80)
    without = verification_sweep(det, truth, blocks=blocks, roads=roads, cls_thresholds=[0.5])
    with_ = verification_sweep(det, truth, blocks=blocks, roads=roads, cls_thresholds=[0.5], data_extent=edge)
    for sw, tp in ((without, 0), (with_, 1)):
        for method in ("location", "both"):
            row = sw[(sw.method == method) & (sw.threshold == (1.0 if method == "location" else 0.5))].iloc[0]
            assert row.tp == tp, (method, tp)
    # Algorithm 1 alone knows no edge
    assert with_[(with_.method == "location_paper") & (with_.threshold == 1.0)].iloc[0].tp == 0


def test_invisible_truth_is_dont_care():
    truth = gpd.GeoDataFrame(
        {"visible_fraction": [1.0, 0.05, 0.9]},
        geometry=[_fp(X0, Y0), _fp(X0 + 50, Y0), _fp(X0 + 100, Y0)],
        crs=CRS,
    )
    # finds the visible one and the worn-away one, misses the third
    pred = gpd.GeoDataFrame({"score": [0.9, 0.8]}, geometry=[_fp(X0, Y0), _fp(X0 + 50, Y0)], crs=CRS)
    s = score_against_truth(pred, truth, crs=CRS, verified_only=False)
    assert (s["n_truth"], s["n_dont_care"], s["n_pred"], s["tp"]) == (2, 1, 1, 1)
    assert s["precision"] == pytest.approx(1.0) and s["recall"] == pytest.approx(0.5)
    strict = score_against_truth(pred, truth, crs=CRS, verified_only=False, min_visible=0.0)
    assert strict["recall"] == pytest.approx(2 / 3)
    # a piece of the worn-away crossing, 2.2 m from its centre (IoU 0.25: unmatched), is ignored;
    # one mostly outside it stays a false positive
    piece = box(X0 + 48, Y0 - 4, X0 + 50, Y0 - 0)                 # wholly inside it
    half_out = box(X0 + 51.5, Y0 - 4, X0 + 53.5, Y0 - 0)          # a quarter inside
    for geom, n_pred in ((piece, 1), (half_out, 2)):
        pr = gpd.GeoDataFrame({"score": [0.9, 0.8]}, geometry=[_fp(X0, Y0), geom], crs=CRS)
        s = score_against_truth(pr, truth, crs=CRS, verified_only=False)
        assert (s["n_pred"], s["tp"], s["fp"]) == (n_pred, 1, n_pred - 1)


def test_truth_cut_by_the_image_edge_counts_by_its_share_inside(tmp_path):
    """Scene labels give the visible share of the paint inside the render grid: a crossing 90 %
    outside the image reads as fully visible, and scores by the 10 % inside (don't care)."""
    import json

    import pyogrio
    from shapely.geometry import box as sbox

    from zebra_gis.verification_report import inside_fraction, scene_extent

    truth = gpd.GeoDataFrame(
        {"visible_fraction": [1.0, 1.0, 1.0]},
        # inside; 90 % outside the right edge; half outside
        geometry=[_fp(X0, Y0), _fp(X0 + 100 + 1.6, Y0), _fp(X0 + 100, Y0 + 40)],
        crs=CRS,
    )
    extent = sbox(X0 - 50, Y0 - 50, X0 + 100, Y0 + 50)
    assert inside_fraction(truth, extent) == pytest.approx([1.0, 0.1, 0.5])
    assert (inside_fraction(truth, None) == 1).all()
    pred = gpd.GeoDataFrame({"score": [0.9]}, geometry=[_fp(X0, Y0)], crs=CRS)
    whole = score_against_truth(pred, truth, crs=CRS, verified_only=False, min_visible=0.2)
    cut = score_against_truth(pred, truth, crs=CRS, verified_only=False, min_visible=0.2, extent=extent)
    assert (whole["n_truth"], whole["recall"]) == (3, pytest.approx(1 / 3))
    assert (cut["n_truth"], cut["n_dont_care"], cut["recall"]) == (2, 1, pytest.approx(0.5))
    # a crossing an eighth inside, centred outside: a detection of that eighth matches its part
    # inside, not the whole footprint (IoU 0.125, centres 1.75 m apart: unmatched)
    third = gpd.GeoDataFrame({"visible_fraction": [1.0]}, geometry=[_fp(X0 + 101.5, Y0 + 40)], crs=CRS)
    seen = gpd.GeoDataFrame({"score": [0.9]}, geometry=[box(X0 + 99.5, Y0 + 36, X0 + 100, Y0 + 44)], crs=CRS)
    assert inside_fraction(third, extent) == pytest.approx(0.125)
    got = score_against_truth(seen, third, crs=CRS, verified_only=False, min_visible=0.1, extent=extent)
    assert (got["n_truth"], got["tp"], got["fp"]) == (1, 1, 0) and got["center_err_median_m"] < 0.01
    assert score_against_truth(seen, third, crs=CRS, verified_only=False, min_visible=0.1)["tp"] == 0
    # the extent comes with the labels GeoPackage (its scene layer), as zebra-gis synth writes it
    gpkg = tmp_path / "labels.gpkg"
    pyogrio.write_dataframe(truth, gpkg, layer="crossings")
    pyogrio.write_dataframe(pd.DataFrame({"seed": [1], "extent": [json.dumps(list(extent.bounds))]}), gpkg,
                            layer="scene")
    assert scene_extent(gpkg).equals(extent)
    pyogrio.write_dataframe(truth, tmp_path / "plain.gpkg", layer="crossings")
    assert scene_extent(tmp_path / "plain.gpkg") is None


def test_scores_need_metres():
    """A CRS in degrees took the 1.5 m tolerance as 1.5 degrees: 30 m misses scored P = R = 1."""
    from zebra_gis.errors import CRSError

    truth = gpd.GeoDataFrame({"crossing_bearing_deg": [0.0]}, geometry=[_fp(X0, Y0)], crs=CRS)
    off = gpd.GeoDataFrame({"score": [0.9], "verified": [True], "crossing_bearing_deg": [0.0]},
                           geometry=[_fp(X0 + 30, Y0)], crs=CRS)
    assert score_against_truth(off, truth, crs=CRS)["tp"] == 0
    for crs, problem in (("EPSG:4326", "in degrees"), ("EPSG:3857", "whose scale there is 1.52"),
                         ("EPSG:2263", "whose unit is 0.3048")):
        with pytest.raises(CRSError, match=f"cannot score in .*{problem}.*ground metres"):
            score_against_truth(off, truth, crs=crs)
    with pytest.raises(CRSError, match="the truth has no CRS"):
        score_against_truth(off, truth.set_crs(None, allow_override=True), crs=CRS)


# --- cases found by mutation testing, second round (thirty-third session)


def test_inside_fraction_of_points_is_one_and_of_footprints_their_share():
    """Truth points (OSM crossings) have no area to cut: their fraction is 1; a footprint half
    across the extent's edge is 0.5, one inside 1, one outside 0."""
    extent = box(0, 0, 100, 100)
    truth = gpd.GeoDataFrame(geometry=[Point(50, 50), box(95, 10, 105, 20), box(10, 10, 20, 20),
                                       box(200, 10, 210, 20)], crs="EPSG:32631")
    assert np.allclose(inside_fraction(truth, extent), [1.0, 0.5, 1.0, 0.0])


def test_osm_truth_is_what_the_chips_looked_at(tmp_path):
    """Without --truth the OSM crossings are the truth, but only those a chip looked at: the layer
    covers the OSM clip (the bbox grown by 300 m), and its not_imaged crossings counted as misses
    made the recall of a corner of the sample 0.067 (9 of 135) instead of 0.45 (9 of 20)."""
    import json
    from pathlib import Path

    from zebra_gis import detect_crossings, write_result
    from zebra_gis.verification_report import evaluate_verification

    sample = Path(__file__).resolve().parents[1] / "sample_data"
    res = detect_crossings(osm=sample / "paris_sample.osm.bz2", imagery=sample / "paris_sample_ortho.tif",
                           mode="corridors", bbox=(2.3625, 48.8605, 2.364625, 48.8625))
    osm = res.layers["osm_crossings"]
    imaged_zebra = int((osm.zebra & (osm.status != "not_imaged")).sum())
    assert imaged_zebra == 20 and int((osm.status == "not_imaged").sum()) == 178
    gpkg = write_result(res, tmp_path / "corner.gpkg")
    r = evaluate_verification(gpkg, tmp_path / "report")
    assert r["truth"] == "OSM zebra crossings" and r["n_truth"] == imaged_zebra and r["osm_not_imaged"] == 178
    run = r["as_run"]
    assert (run["tp"], run["fp"], run["fn"]) == (9, 0, 11) and run["recall"] == pytest.approx(0.45)
    saved = json.loads(r["json"].read_text())
    assert saved["n_truth"] == 20 and saved["osm_not_imaged"] == 178


def test_every_scorer_hides_the_same_truths_by_default():
    """`zebra-gis evaluate --min-visible` (0.2), evaluate_verification, score_against_truth,
    verification_sweep and the demo: one don't-care threshold (score_against_truth and the sweep
    used 0.3, so the demo scored 94 of the sample's truths where `evaluate --detections` on its
    output scored 101)."""
    import inspect

    from zebra_gis import cli
    from zebra_gis.demo import score_on_labels
    from zebra_gis.evaluate import evaluate_scene, evaluate_yolo_folder
    from zebra_gis.verification_report import evaluate_verification

    opt = next(p for p in cli.evaluate_command.params if p.name == "min_visible")
    defaults = {f.__name__: inspect.signature(f).parameters["min_visible"].default
                for f in (score_against_truth, verification_sweep, evaluate_verification, score_on_labels,
                          evaluate_scene, evaluate_yolo_folder)}
    assert defaults == dict.fromkeys(defaults, opt.default) and opt.default == pytest.approx(0.2), defaults


def _street_run(path, xs, osm, *, half_m: float = 300.0):
    """A hand-made `zebra-gis detect` GeoPackage: a street along x (``half_m`` either side of X0,
    10 m wide, a block on each side), a verified detection at each of ``xs`` (scores 0.9, 0.8, ...)
    and the ``osm_crossings`` layer ``osm``."""
    roads = gpd.GeoDataFrame({"edge_id": [0], "width_m": [10.0], "bearing_deg": [90.0]},
                             geometry=[LineString([(X0 - half_m, Y0), (X0 + half_m, Y0)])], crs=CRS)
    blocks = gpd.GeoDataFrame({"block_id": [1, 2]},
                              geometry=[box(X0 - half_m, Y0 + 5, X0 + half_m, Y0 + 80),
                                        box(X0 - half_m, Y0 - 80, X0 + half_m, Y0 - 5)], crs=CRS)
    n = len(xs)
    det = gpd.GeoDataFrame({"score": [round(0.9 - 0.1 * k, 1) for k in range(n)], "cls_score": [0.95] * n,
                            "verified": [True] * n}, geometry=[_fp(x, Y0) for x in xs], crs=CRS)
    for name, layer in (("crossing_footprints", det), ("blocks", blocks), ("roads", roads), ("osm_crossings", osm)):
        layer.to_file(path, layer=name, driver="GPKG")
    return path


def _osm_run(path, osm_offsets_m):
    """:func:`_street_run` with a 400 m street, three detections 100 m apart, and an OSM zebra node
    beside each, ``osm_offsets_m`` metres along the street."""
    xs = [X0 - 100, X0, X0 + 100]
    osm = gpd.GeoDataFrame({"osm_id": [1, 2, 3], "zebra": [True] * 3, "status": ["seen"] * 3},
                           geometry=[Point(x + d, Y0) for x, d in zip(xs, osm_offsets_m, strict=True)], crs=CRS)
    return _street_run(path, xs, osm, half_m=200.0)


def test_osm_truth_matches_within_the_conflation_radius(tmp_path):
    """OSM crossing nodes are points placed by hand, often metres off the paint: against OSM truth a
    detection matches within the conflation's 5 m (``--match-distance``), not the 1.5 m of labelled
    footprints, which counted a detection 3 m from its node as a false positive and the node as a
    miss. Labelled truth keeps IoU >= 0.3 or 1.5 m, and --match-distance is refused with it."""
    import inspect
    import json

    from click.testing import CliRunner

    from zebra_gis import verification_report
    from zebra_gis.cli import main
    from zebra_gis.conflate import conflate_with_osm
    from zebra_gis.errors import OptionError
    from zebra_gis.verification_report import evaluate_verification

    gpkg = _osm_run(tmp_path / "run.gpkg", [0.4, 3.0, 8.0])   # nodes 0.4 m, 3 m and 8 m off
    r = evaluate_verification(gpkg, tmp_path / "rep")
    run = r["as_run"]
    assert (run["tp"], run["fp"], run["fn"]) == (2, 1, 1) and run["precision"] == pytest.approx(2 / 3)
    assert r["match_distance_m"] == 5.0 and r["truth"] == "OSM zebra crossings"
    near_m = inspect.signature(conflate_with_osm).parameters["near_m"].default
    assert verification_report.OSM_MATCH_DISTANCE_M == near_m == 5.0
    assert run["center_err_median_m"] == pytest.approx(1.7)
    none = r["sweep"][r["sweep"].method == "none"].iloc[0]
    assert (none.tp, none.accepted, none.n_truth) == (2, 3, 3)
    assert json.loads(r["json"].read_text())["match_distance_m"] == 5.0
    # the option: 1.5 m gives the old count, 10 m takes the third node too
    res = CliRunner().invoke(main, ["evaluate", "--detections", str(gpkg), "--out", str(tmp_path / "r15"),
                                    "--match-distance", "1.5"])
    assert res.exit_code == 0, res.output
    assert "matched at centres within 1.5 m" in res.output and "as run (verified): P=0.333 R=0.333" in res.output
    r10 = evaluate_verification(gpkg, tmp_path / "r10", match_distance_m=10)["as_run"]
    assert (r10["tp"], r10["fp"], r10["fn"]) == (3, 0, 0)
    res = CliRunner().invoke(main, ["evaluate", "--detections", str(gpkg), "--out", str(tmp_path / "r5")])
    assert res.exit_code == 0 and "matched at centres within 5 m" in res.output and "P=0.667 R=0.667" in res.output
    # labelled footprints: IoU >= 0.3 or 1.5 m, the option refused (library and command line)
    labels = tmp_path / "labels.gpkg"
    gpd.GeoDataFrame({"visible_fraction": [1.0]}, geometry=[_fp(X0 + 3.0, Y0)], crs=CRS).to_file(
        labels, layer="crossings", driver="GPKG")
    lab = evaluate_verification(gpkg, tmp_path / "rl", truth=labels)
    # a footprint 3 m along the street from the detection: IoU 0.14 and 3 m apart, no match
    assert lab["match_distance_m"] == 1.5 and (lab["as_run"]["tp"], lab["as_run"]["fn"]) == (0, 1)
    with pytest.raises(OptionError, match="applies to OSM truth only"):
        evaluate_verification(gpkg, tmp_path / "rx", truth=labels, match_distance_m=5)
    for extra in (["--detections", str(gpkg), "--truth", str(labels)], ["--images", "x", "--labels", "y"]):
        res = CliRunner().invoke(main, ["evaluate", *extra, "--out", str(tmp_path / "ry"), "--match-distance", "5"])
        assert res.exit_code == 2 and "--match-distance applies to --detections without --truth" in res.output


def test_osm_crossings_whose_tags_do_not_say_zebra_are_dont_care(tmp_path):
    """Against OSM truth, a detection on a crossing tagged ``crossing=traffic_signals`` or
    ``uncontrolled`` without ``crossing:markings`` (painted as a zebra in much of Europe, OSM does not
    say) is neither a hit nor a false positive; one on a crossing tagged unmarked is a false positive,
    and a zebra node nobody found a miss. Before, all three counted as false positives (P 0.25 here;
    the demo's output: 36 false positives, 29 of them on such crossings, P 0.640 -> 0.901)."""
    import json

    from zebra_gis.verification_report import evaluate_verification, osm_truth

    xs = [X0 - 200, X0 - 100, X0, X0 + 100]  # on a zebra, a signal crossing, an unmarked one, nothing
    osm = gpd.GeoDataFrame(
        {"osm_id": [1, 2, 3, 4, 5],
         "zebra": [True, False, False, True, False],
         "crossing": ["uncontrolled", "traffic_signals", "unmarked", "uncontrolled", "uncontrolled"],
         "crossing_markings": ["zebra", None, "no", "zebra", "yes"],
         "status": ["seen"] * 5},
        # the fourth (a zebra) and fifth (markings=yes) have no detection
        geometry=[Point(xs[0] + 1, Y0), Point(xs[1] - 1, Y0), Point(xs[2], Y0), Point(X0 + 200, Y0),
                  Point(X0 + 250, Y0)], crs=CRS)
    gpkg = _street_run(tmp_path / "run.gpkg", xs, osm)
    t = osm_truth(osm)
    assert list(t["osm_id"]) == [1, 2, 4, 5] and list(t["maybe"]) == [False, True, False, True]
    r = evaluate_verification(gpkg, tmp_path / "rep")
    run = r["as_run"]
    assert (run["tp"], run["fp"], run["fn"]) == (1, 2, 1)
    assert run["precision"] == pytest.approx(1 / 3) and run["recall"] == pytest.approx(0.5)
    assert r["n_truth"] == 2 and r["osm_maybe"] == 2
    none = r["sweep"][r["sweep"].method == "none"].iloc[0]
    assert (none.tp, none.accepted, none.n_truth) == (1, 3, 2)
    doc = json.loads(r["json"].read_text())
    assert doc["n_truth"] == 2 and doc["osm_maybe"] == 2


def test_a_crossing_mapped_as_a_node_and_a_crossing_way_is_one_osm_truth(tmp_path):
    """Where sidewalks are drawn a zebra is mapped twice: a highway=crossing node on the road and a
    footway=crossing way through it (Helsinki's clip: 51 such nodes). The conflation takes them as
    one crossing; as OSM truth they were two, so the one detection on it matched one and the other
    counted as a miss (R 0.5 here). The way is don't care beside its zebra node; a zebra way whose
    node says nothing of paint (a maybe) stays the truth."""
    from zebra_gis.verification_report import evaluate_verification

    xs = [X0 - 100, X0 + 100]
    osm = gpd.GeoDataFrame(
        {"osm_id": [1, 1, 2, 2], "osm_type": ["node", "way", "node", "way"],  # (ids of nodes and ways may clash)
         "zebra": [True, True, False, True], "crossing": ["uncontrolled", "uncontrolled", "uncontrolled", "marked"],
         "crossing_markings": ["zebra", "zebra", "yes", "zebra"], "status": ["seen"] * 4},
        geometry=[Point(xs[0], Y0), LineString([(xs[0], Y0 - 6), (xs[0], Y0 + 6)]),
                  Point(xs[1], Y0), LineString([(xs[1], Y0 - 6), (xs[1], Y0 + 6)])], crs=CRS)
    gpkg = _street_run(tmp_path / "run.gpkg", xs, osm)
    r = evaluate_verification(gpkg, tmp_path / "rep")
    run = r["as_run"]
    assert (run["tp"], run["fp"], run["fn"]) == (2, 0, 0) and run["recall"] == pytest.approx(1.0)
    assert (r["n_truth"], r["osm_maybe"]) == (2, 2)
    none = r["sweep"][r["sweep"].method == "none"].iloc[0]
    assert (none.tp, none.n_truth) == (2, 2)


def test_osm_truth_without_zebra_tags_leaves_out_the_crossings_tagged_unmarked(tmp_path):
    """Where no OSM crossing says zebra (Helsinki tags none) every crossing is the truth, but not
    one whose tags rule paint out: a detection on a crossing tagged unmarked is a false positive
    and the unmarked crossing no miss (it was counted as a found truth)."""
    from zebra_gis.verification_report import evaluate_verification

    xs = [X0 - 100, X0 + 100]
    osm = gpd.GeoDataFrame({"osm_id": [1, 2, 3], "zebra": [False] * 3,
                            "crossing": ["uncontrolled", "unmarked", "traffic_signals"],
                            "crossing_markings": ["yes", "no", None], "status": ["seen"] * 3},
                           geometry=[Point(xs[0], Y0), Point(xs[1], Y0), Point(X0 + 200, Y0)], crs=CRS)
    gpkg = _street_run(tmp_path / "run.gpkg", xs, osm)
    r = evaluate_verification(gpkg, tmp_path / "rep")
    run = r["as_run"]
    assert r["truth"] == "OSM crossings" and r["n_truth"] == 2 and r["osm_maybe"] == 0
    assert (run["tp"], run["fp"], run["fn"]) == (1, 1, 1)


def test_an_empty_truth_layer_is_reported_with_a_warning(tmp_path, caplog):
    """`evaluate --detections --truth` with a truth layer without crossings (allowed) scores every
    detection a false positive and has no recall (empty in verification.csv, as_run empty): a WARNING
    line says so (until the fortieth session nothing did). The 9 detections of a corner of the sample."""
    import logging
    from pathlib import Path

    import pyogrio

    from zebra_gis import detect_crossings, write_result
    from zebra_gis.verification_report import evaluate_verification

    sample = Path(__file__).resolve().parents[1] / "sample_data"
    res = detect_crossings(osm=sample / "paris_sample.osm.bz2", imagery=sample / "paris_sample_ortho.tif",
                           mode="corridors", bbox=(2.3625, 48.8605, 2.364625, 48.8625))
    gpkg = write_result(res, tmp_path / "corner.gpkg")
    empty = tmp_path / "empty_truth.gpkg"
    truth = pyogrio.read_dataframe(sample / "paris_sample_labels.gpkg", layer="crossings")
    pyogrio.write_dataframe(truth.iloc[:0], empty, layer="crossings")
    with caplog.at_level(logging.WARNING, logger="zebra_gis.evaluate"):
        r = evaluate_verification(gpkg, tmp_path / "report", truth=empty)
    assert (r["n_truth"], r["n_detections"], r["as_run"]) == (0, 9, {})
    base = r["sweep"][r["sweep"].method == "none"].iloc[0]
    assert base.precision == 0.0 and np.isnan(base.recall)
    said = [m.getMessage() for m in caplog.records if "no truth crossing" in m.getMessage()]
    assert said == ["empty_truth.gpkg:crossings: no truth crossing to score against (an empty truth layer: a scene "
                    "without crossings; the run's verified decision is not scored (as_run empty)); recall is n/a "
                    "(0 / 0: null in metrics.json) and all 9 detections are false positives (precision 0, F1 0 at "
                    "every threshold)"]


def test_the_fallback_zone_of_an_output_across_the_antimeridian():
    """An output whose run_info names no metric CRS is scored in the zone of its footprints: of
    their centroid before, lon 0 for footprints at lon 179.99 and -179.99 (EPSG:32730 at lat -17);
    now of their bounds' middle, 180° (zone 1 there; 60 would do)."""
    from zebra_gis.geo import utm_crs_of_data as _fallback_metric_crs  # (the report's zone)

    fiji = gpd.GeoDataFrame(geometry=[box(179.99, -17.0, 179.9901, -16.9999), box(-179.9901, -17.0, -179.99, -16.9999)],
                            crs=4326)
    assert _fallback_metric_crs(fiji).to_epsg() in (32760, 32701)  # 180°: zone 60 or 1
    chukotka = gpd.GeoDataFrame(geometry=[Point(-179.99, 65.0), Point(-179.97, 65.1)], crs=4326)
    assert _fallback_metric_crs(chukotka).to_epsg() == 32601
    paris = gpd.GeoDataFrame(geometry=[box(2.35, 48.86, 2.351, 48.861)], crs=4326).to_crs(32631)
    assert _fallback_metric_crs(paris).to_epsg() == 32631
