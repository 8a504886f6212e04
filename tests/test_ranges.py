"""The numeric options zebra-gis and the QGIS plugin share take their bounds and defaults from
zebra_gis.ranges, and the library checks them with the same ranges (the QGIS side is compared in
tests/qgis/test_processing.py)."""

from __future__ import annotations

import math

import click
import pytest

from zebra_gis import ranges
from zebra_gis.errors import OptionError

#: (command, option's parameter name, range)
CLI_OPTIONS = [
    ("detect", "score_threshold", ranges.SCORE_THRESHOLD),
    ("detect", "cls_threshold", ranges.CLS_THRESHOLD),
    ("detect", "threads", ranges.THREADS),
    ("roads", "tolerance", ranges.TOLERANCE_M),
    ("export-osm", "max_dist_m", ranges.MAX_DIST_M),
    ("evaluate", "cls_threshold", ranges.CLS_THRESHOLD),
]


def _param(command: str, name: str) -> click.Parameter:
    from zebra_gis.cli import main

    return next(p for p in main.commands[command].params if p.name == name)


@pytest.mark.parametrize(("command", "name", "r"), CLI_OPTIONS, ids=[f"{c} {n}" for c, n, _ in CLI_OPTIONS])
def test_the_command_line_takes_its_bounds_and_defaults_from_the_shared_ranges(command, name, r):
    p = _param(command, name)
    t = p.type
    assert (t.min, t.max, t.min_open, t.max_open) == (r.low, r.high, r.low_open, r.high_open)
    assert isinstance(t, click.IntRange) == r.integer
    assert p.default == r.default
    # and the values either side of each bound are taken or refused as the range says
    step = 1 if r.integer else 1e-3
    for bound in (r.low, r.high):
        for v in (bound - step, bound, bound + step):
            try:
                t.convert(str(v), p, None)
                took = True
            except click.BadParameter:
                took = False
            assert took == (v in r), (command, name, v)


def test_osm_margin_is_the_shared_range_on_the_command_line_and_in_the_library(tmp_path):
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.pipeline import detect_crossings

    r = ranges.OSM_MARGIN_M
    assert _param("detect", "osm_margin").default == "300" == f"{r.default:g}"
    assert 0 in r and 99_999.5 in r and 100_000 not in r and -1 not in r and math.nan not in r
    res = CliRunner().invoke(main, ["detect", "--osm", "x.osm", "--imagery", "x.tif", "--osm-margin", "100000",
                                    "--out", str(tmp_path / "o.gpkg")])
    assert res.exit_code == 2 and "'100000' is neither metres (0 to 100000) nor 'all'" in res.output, res.output
    with pytest.raises(OptionError, match=r"^osm_margin_m=100000 must be a number >= 0 and < 100000$"):
        detect_crossings(osm="x.osm", imagery="x.tif", osm_margin_m=100_000)


@pytest.mark.parametrize(("kw", "message"), [
    ({"score_threshold": 0.0}, r"^score_threshold=0 must be a number > 0 and <= 1$"),
    ({"score_threshold": 1.5}, r"^score_threshold=1.5 must be a number > 0 and <= 1$"),
    ({"cls_threshold": -0.1}, r"^cls_threshold=-0.1 must be a number >= 0 and <= 1$"),
])
def test_the_library_checks_the_thresholds_with_the_shared_ranges(kw, message):
    """detect_crossings refuses what --score-threshold and --cls-threshold refuse (and 1, which
    keeps nothing, is taken by all three: the command line refused it)."""
    from zebra_gis.pipeline import detect_crossings

    with pytest.raises(OptionError, match=message):
        detect_crossings(osm="x.osm", imagery="x.tif", **kw)
    assert 1.0 in ranges.SCORE_THRESHOLD and 0.0 not in ranges.SCORE_THRESHOLD


@pytest.mark.parametrize("value", [math.nan, 0.4, 100.5])
def test_the_export_checks_max_dist_with_the_shared_range(tmp_path, value):
    """write_osm_review refused no distance (NaN skipped every crossing: "none lies within nan m")."""
    from zebra_gis.export.osm import write_osm_review

    with pytest.raises(OptionError, match=r"^max_dist_m=.* must be a number >= 0.5 and <= 100$"):
        write_osm_review(tmp_path / "none.gpkg", tmp_path / "r.osm", max_dist_m=value)
    assert not (tmp_path / "r.osm").exists()


def test_a_range_holds_finite_numbers_only():
    r = ranges.NumberRange("x", 0.0, 1.0, low_open=True)
    assert [v in r for v in (0.0, 1e-9, 1.0, 1.0 + 1e-9, math.inf, math.nan, True, "0.5")] == [
        False, True, True, False, False, False, False, False]
    assert 2 in ranges.THREADS and 2.5 not in ranges.THREADS and 257 not in ranges.THREADS
    assert ranges.THREADS.check(3) == 3 and isinstance(ranges.THREADS.check(3.0), int)


@pytest.mark.parametrize(("value", "took"), [(0.05, False), (0.1, True), (50, True), (60, False)])
def test_match_distance_is_the_shared_range_on_the_command_line_and_in_the_library(tmp_path, value, took):
    """evaluate --match-distance took 0.1 to 50 and evaluate_verification any positive distance
    (0.05 and 60 m passed the library): both check ranges.MATCH_DISTANCE_M, whose default is the
    conflation's radius. The command line's default stays None (the option applies to OSM truth only)."""
    from zebra_gis.conflate import NEAR_M
    from zebra_gis.verification_report import OSM_MATCH_DISTANCE_M, evaluate_verification

    r = ranges.MATCH_DISTANCE_M
    assert r.default == OSM_MATCH_DISTANCE_M == NEAR_M == 5.0
    p = _param("evaluate", "match_distance")
    assert (p.type.min, p.type.max, p.type.min_open, p.type.max_open) == (r.low, r.high, False, False)
    assert p.default is None and (value in r) == took
    try:
        p.type.convert(str(value), p, None)
        cli_took = True
    except click.BadParameter:
        cli_took = False
    assert cli_took == took
    if took:  # past the range check: the missing file is what is refused
        from zebra_gis.errors import InputFileNotFoundError

        with pytest.raises(InputFileNotFoundError, match="x.gpkg does not exist"):
            evaluate_verification(tmp_path / "x.gpkg", tmp_path / "out", match_distance_m=value)
    else:
        with pytest.raises(OptionError, match=rf"^match_distance_m={value:g} must be a number >= 0.1 and <= 50; "
                                              r"fix --match-distance$"):
            evaluate_verification(tmp_path / "x.gpkg", tmp_path / "out", match_distance_m=value)
