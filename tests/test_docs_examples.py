"""The documentation's Python examples run as written on the shipped sample, and print its numbers.

The code blocks are read from README.md and docs/road_model.md and executed; only the
placeholder file names are replaced by the sample's (and the README's whole-file detection is
limited to a part of the sample, to stay fast). The counts the sample's README quotes are read
from its text, so neither the examples nor the quoted numbers can drift from the code unnoticed.
"""

from __future__ import annotations

import json
import re
import sqlite3
from contextlib import closing
from pathlib import Path

import pyogrio
import pytest
import rasterio

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"
OSM = SAMPLE / "paris_sample.osm.bz2"
ORTHO = SAMPLE / "paris_sample_ortho.tif"
# the ~180 m x 150 m part of the sample that tests/test_pipeline.py runs on
BBOX = (2.3622, 48.8609, 2.3649, 48.8623)


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), flags=re.S)


def _substitute(code: str, subs: dict[str, str]) -> str:
    for old, new in subs.items():
        # the example no longer has this shape: update the substitutions with it
        assert old in code, f"{old!r} is not in the example any more"
        code = code.replace(old, new)
    return code


def _quoted(pattern: str, text: str) -> tuple[int, ...]:
    """The integers a documentation sentence quotes (whitespace and line breaks as one space)."""
    m = re.search(pattern, re.sub(r"\s+", " ", text))
    assert m is not None, pattern
    return tuple(int(g) for g in m.groups())


def test_the_readme_python_example_runs_on_the_sample(tmp_path):
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    (code,) = _python_blocks(ROOT / "README.md")
    out = tmp_path / "crossings.gpkg"
    code = _substitute(code, {
        '"city.osm.pbf"': repr(str(OSM)), '"ortho.tif"': repr(str(ORTHO)), '"crossings.gpkg"': repr(str(out)),
        'mode="corridors")': f'mode="corridors", bbox={BBOX!r})',
    })
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    res, crossings, model = ns["res"], ns["crossings"], ns["model"]
    # "GeoDataFrame, EPSG:4326 by default"; the part of the sample holds 14 crossings, all verified
    assert crossings.crs.to_epsg() == 4326
    assert (len(crossings), int(crossings["verified"].sum()), res.stats["chips"]) == (14, 14, 12)
    # the pedestrian graph: a node per block, an edge per crossing link, keyed by crossing_id
    G, links = ns["G"], res.layers["crossing_links"]
    assert (G.number_of_nodes(), G.number_of_edges()) == (len(res.layers["blocks"]), len(links))
    assert sorted(k for _, _, k in G.edges(keys=True)) == sorted(links.crossing_id)
    # the GeoPackage has the layers the README lists, in its order
    listed = re.search(r"\*\*GeoPackage\*\* layers, styled for QGIS: (.*?); conflation", readme, flags=re.S)
    assert listed is not None
    names = re.findall(r"`(\w+)`", listed.group(1))
    assert [n for n in pyogrio.list_layers(out)[:, 0] if n != "layer_styles"] == names
    # run_info as docs/pipeline.md describes it: key / value rows, text as is, the rest JSON, NULL for none
    with closing(sqlite3.connect(out)) as con:
        assert [r[1] for r in con.execute("PRAGMA table_info(run_info)")][-2:] == ["key", "value"]
        kv = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert kv["mode"] == "corridors" and kv["rule"] == "both"
    with pytest.raises(json.JSONDecodeError):  # text is stored as it is, not JSON-encoded
        json.loads(kv["mode"])
    assert json.loads(kv["stat_verified"]) == 14 and json.loads(kv["imagery_synthetic"]) is True
    assert json.loads(kv["bbox"]) == list(BBOX) and len(json.loads(kv["osm_bbox"])) == 4
    assert kv["attribution"] is None
    # "roads, intersections, blocks, osm_crossings (UTM)"
    assert model.crs.to_epsg() == 32631
    assert (len(model.roads), len(model.intersections), len(model.blocks), len(model.osm_crossings)) == \
        (149, 71, 45, 262)


def test_the_road_model_example_gives_the_counts_the_sample_readme_quotes():
    (code,) = _python_blocks(ROOT / "docs" / "road_model.md")
    ns: dict = {}
    exec(compile(_substitute(code, {'"sample_data/': f'"{SAMPLE.as_posix()}/'}), "road_model.md", "exec"), ns)
    model = ns["model"]
    assert model.crs.to_epsg() == 32631
    text = (SAMPLE / "README.md").read_text(encoding="utf-8")
    assert _quoted(r"Content: (\d+) nodes, (\d+) ways", text) == \
        (model.stats["osm_nodes_in_file"], model.stats["osm_ways_in_file"]) == (850, 168)
    roads, inter, signals, blocks, edge = _quoted(
        r"drivable network: (\d+) street segments, (\d+) intersections \((\d+) signalised\), (\d+) blocks "
        r"\((\d+) of them closed by the edge of the data", text)
    assert (len(model.roads), len(model.intersections), int(model.intersections["traffic_signals"].sum()),
            len(model.blocks), int(model.blocks["at_data_edge"].sum())) == (roads, inter, signals, blocks, edge)
    total, highway, zebra, signal_nodes = _quoted(
        r"(\d+) crossing nodes: (\d+) `highway=crossing` \((\d+) zebra.*?\) and (\d+) signal nodes", text)
    oc = model.osm_crossings
    kinds = oc["tags"].map(lambda t: json.loads(t).get("highway"))
    assert (len(oc), int((kinds == "crossing").sum()), int(oc["zebra"].sum()),
            int((kinds == "traffic_signals").sum())) == (total, highway, zebra, signal_nodes)
    # docs/road_model.md: "146 of the sample's 149 segments take their class default"
    assert _quoted(r"\((\d+) of the sample's (\d+) segments take their class default\)",
                   (ROOT / "docs" / "road_model.md").read_text(encoding="utf-8")) == \
        (int((model.roads["width_source"] == "default").sum()), len(model.roads))


def test_the_sample_readme_describes_the_shipped_render():
    text = (SAMPLE / "README.md").read_text(encoding="utf-8")
    labels = SAMPLE / "paris_sample_labels.gpkg"
    crossings = pyogrio.read_dataframe(labels, layer="crossings", read_geometry=False)
    n, zebra, diagonal, negatives = _quoted(
        r"\(the shipped render: (\d+) crossings, (\d+) zebra and (\d+) diagonal, (\d+) negatives\)", text)
    assert (len(crossings), int((crossings["style"] == "zebra").sum()), int((crossings["style"] == "diagonal").sum()),
            len(pyogrio.read_dataframe(labels, layer="negatives", read_geometry=False))) == (n, zebra, diagonal, negatives)
    width, height = _quoted(r"EPSG:32631 \(WGS 84 / UTM 31N\), (\d+) × (\d+) px", text)
    with rasterio.open(ORTHO) as src:
        assert (src.width, src.height, src.count, src.res, src.crs.to_epsg()) == (width, height, 3, (0.1, 0.1), 32631)
        assert src.tags(ns="IMAGE_STRUCTURE")["COMPRESSION"] == "YCbCr JPEG" and src.overviews(1)
