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
    # docs/pipeline.md's layers table names every field of the detected layers (crossings: with "Fields")
    pipeline = (ROOT / "docs" / "pipeline.md").read_text(encoding="utf-8")
    section = pipeline[pipeline.index("## Layers (GeoPackage"):pipeline.index("### A crossing for a robot")]
    cells = [re.match(r"\|([^|]*)\|[^|]*\|(.*)", line) for line in section.splitlines() if line.startswith("| `")]
    rows = {layer: set(re.findall(r"`([a-z_][a-z0-9_]*)`", c.group(2)))
            for c in cells if c is not None for layer in re.findall(r"`(\w+)`", c.group(1))}
    rows["crossings"] |= set(re.findall(r"`([a-z_][a-z0-9_]*)`", section[section.index("### Fields"):]))
    for layer in ("crossings", "crossing_footprints", "crossing_links", "chips", "osm_crossings"):
        fields = list(pyogrio.read_info(out, layer=layer)["fields"])
        assert [f for f in fields if f not in rows[layer]] == [], layer
    # docs/pipeline.md's sqlite3 example: with its functions defined, a plain UPDATE passes the R-tree triggers
    (edit,) = [re.sub(r"(?m)^  ", "", b) for b in _python_blocks(ROOT / "docs" / "pipeline.md")]
    edited = tmp_path / "edited.gpkg"
    edited.write_bytes(out.read_bytes())
    ens: dict = {}
    exec(compile(_substitute(edit, {'"crossings.gpkg"': repr(str(edited))}), "pipeline.md", "exec"), ens)
    with closing(ens["con"]) as con:
        geom = [r[1] for r in con.execute("PRAGMA table_info(crossings)") if r[2] == "POINT"][0]
        con.execute(f"UPDATE crossings SET verified = 0, {geom} = {geom} WHERE crossing_id = 1")
        con.commit()
        assert con.execute("SELECT COUNT(*) FROM crossings WHERE verified = 1").fetchone() == (13,)
    # and every field its crossings row lists is in the file
    listed = re.findall(r"`([a-z_][a-z0-9_]*)`", next(ln for ln in section.splitlines() if ln.startswith("| `crossings`")))
    assert set(listed[1:]) <= set(pyogrio.read_info(out, layer="crossings")["fields"])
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


# the pages whose commands, names and paths are checked below (the model card's training history is
# mostly past sessions' commands, checked too: its options must still exist)
DOCS = [ROOT / "README.md"] + [ROOT / "docs" / f"{n}.md" for n in
                               ("pipeline", "road_model", "orientation", "qgis", "xyz", "realism", "model_card")]


def _doc_commands() -> list[tuple[str, str, str, str]]:
    """(page, command, global options, rest of the line) of every ``zebra-gis CMD ...`` in the docs."""
    found = []
    for page in DOCS:
        # continuation lines joined; a `$(python -c ...)` inside a command is not its option
        text = re.sub(r"\$\([^)]*\)", "X", re.sub(r"\\\n\s*", " ", page.read_text(encoding="utf-8")))
        for m in re.finditer(r"zebra-gis((?:\s+-[qv]+|\s+--debug)*)\s+([a-z][a-z-]*)([^`\n]*)", text):
            rest = re.split(r"\s#|&&|\||;", m.group(3))[0]  # up to a comment or the next command
            found.append((page.name, m.group(2), m.group(1), rest))
    return found


def test_every_documented_cli_command_option_and_choice_exists():
    import click

    from zebra_gis.cli import main

    def opts(cmd: click.Command) -> set[str]:
        return {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)} | {"-h", "--help"}

    found = _doc_commands()
    assert len(found) > 100  # README, pipeline, model card ...: the regex still finds them
    bad, n = [], 0
    for page, name, glob, rest in found:
        cmd = main.commands.get(name)
        if cmd is None:
            bad.append(f"{page}: no command {name!r}")
            continue
        for o in re.findall(r"(?<![\w-])(--?[a-zA-Z][\w-]*)", glob):
            n += 1
            if o not in opts(main):
                bad.append(f"{page}: zebra-gis {o} (before the command)")
        for o in re.findall(r"(?<![\w-])(--?[a-zA-Z][\w-]*)", rest):
            n += 1
            if o not in opts(cmd):
                bad.append(f"{page}: zebra-gis {name} {o}")
        for p in cmd.params:  # `--mode intersections|corridors`: every value shown is a choice
            if isinstance(p.type, click.Choice):
                for o in p.opts:
                    for v in re.findall(re.escape(o) + r"[ =]([A-Za-z0-9_|]+)", rest):
                        bad += [f"{page}: {name} {o} {c}" for c in v.split("|") if c not in p.type.choices]
    # an option named on its own (`--location-rule paper`) is some command's
    every = set().union(opts(main), *(opts(c) for c in main.commands.values()))
    others = {"--no-deps", "--no-binary", "--system-site-packages", "--file", "--xyz"}  # pip, pyproj, gdal2tiles
    others |= {o for script in [*(ROOT / "benchmarks").glob("*.py"), *(ROOT / "scripts").glob("*.py")]
               for o in re.findall(r"[\"'](--[a-z][\w-]*)[\"']", script.read_text(encoding="utf-8"))}
    for page in DOCS:
        text = page.read_text(encoding="utf-8")
        bad += [f"{page.name}: {o}" for o in sorted(set(re.findall(r"`(--[a-z][\w-]*)(?![\w<-])", text)) - every - others)]
    # realism.md: "Every degradation has a `--no-<name>` switch (`wear`, `shadows`, ...)"
    switches = re.search(r"`--no-<name>` switch \((.*?)\)", (ROOT / "docs" / "realism.md").read_text(encoding="utf-8"),
                         flags=re.S)
    assert switches is not None
    for cmd in ("synth", "synth-patches"):
        bad += [f"synth: --no-{s}" for s in re.findall(r"`([a-z-]+)`", switches.group(1))
                if f"--no-{s}" not in opts(main.commands[cmd])]
    assert not bad, bad
    assert n > 200


def test_documented_benchmark_options_and_paths_exist():
    bad = []
    for page in DOCS:
        text = re.sub(r"\\\n\s*", " ", page.read_text(encoding="utf-8"))
        for m in re.finditer(r"((?:benchmarks|scripts)/[\w/]+\.py)([^`\n]*)", text):
            script = ROOT / m.group(1)
            if not script.exists():
                bad.append(f"{page.name}: {m.group(1)}")
                continue
            src = script.read_text(encoding="utf-8")
            for o in re.findall(r"(?<![\w-])(--[a-z][\w-]*)", re.split(r"\s#|&&|\|", m.group(2))[0]):
                if f'"{o}"' not in src and f"'{o}'" not in src:
                    bad.append(f"{page.name}: {m.group(1)} {o}")
        # repository paths and relative links
        paths = re.findall(r"(?<![\w/.$-])((?:sample_data|benchmarks|scripts|tests|zebra_gis|docs|qgis_plugin)"
                           r"/[\w./-]*\w)", text)
        links = [page.parent / t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text)
                 if not t.startswith(("http", "#", "mailto"))]
        bad += [f"{page.name}: {p}" for p in paths if not (ROOT / p).exists() and not p.endswith("_")]
        bad += [f"{page.name}: link {p}" for p in links if not p.exists()]
    assert not bad, bad


def test_every_dotted_zebra_gis_name_in_the_docs_exists():
    import importlib

    bad, n = [], 0
    for page in DOCS:
        for ref in sorted(set(re.findall(r"\b(zebra_gis(?:\.[A-Za-z_]\w*)+)", page.read_text(encoding="utf-8")))):
            n += 1
            parts = ref.split(".")
            for i in range(len(parts), 0, -1):
                try:
                    obj = importlib.import_module(".".join(parts[:i]))
                except ModuleNotFoundError as e:
                    if not (e.name or "").startswith("zebra_gis"):  # torch, without the [train] extra
                        obj, i = None, len(parts)
                        break
                    continue
                break
            for attr in parts[i:]:
                if not hasattr(obj, attr):  # (the loop is empty where an optional dependency is missing)
                    bad.append(f"{page.name}: {ref}")
                    break
                obj = getattr(obj, attr)
    assert not bad, bad
    assert n > 50


def test_the_road_model_page_documents_every_column_of_its_layers(tmp_path):
    import zebra_gis

    text = (ROOT / "docs" / "road_model.md").read_text(encoding="utf-8")
    model = zebra_gis.road_model_from_file(str(OSM), bbox=BBOX)
    layers = ["roads", "intersections", "osm_crossings", "blocks"]
    heads = [f"## `{name}`" for name in layers] + ["## Numbers"]
    for i, layer in enumerate(layers):
        section = text[text.index(heads[i]):text.index(heads[i + 1])]
        named = set(re.findall(r"`([a-z_][a-z0-9_]*)`", section))
        columns = [c for c in getattr(model, layer).columns if c != "geometry"]
        assert [c for c in columns if c not in named] == [], layer


def test_the_model_card_names_every_metadata_key_of_the_shipped_models():
    from zebra_gis.models.runtime import OnnxModel, package_model_path

    card = (ROOT / "docs" / "model_card.md").read_text(encoding="utf-8")
    summary = card[:card.index("**Shipped detector")]  # the paragraph listing the keys
    named = set(re.findall(r"`(\w+)`", summary))
    for name in ("detector.onnx", "classifier.onnx"):
        keys = OnnxModel(package_model_path(name), threads=1).metadata
        assert sorted(k for k in keys if k not in named) == [], name


def test_the_keywords_the_docs_pass_to_zebra_gis_functions_exist():
    import importlib
    import inspect
    import pkgutil

    import zebra_gis

    modules = [zebra_gis] + [importlib.import_module(m.name) for m in
                             pkgutil.walk_packages(zebra_gis.__path__, "zebra_gis.")
                             if not m.name.startswith("zebra_gis.training") and "._" not in m.name]

    def resolve(name: str):
        head, _, attr = name.rpartition(".")
        if head:  # zebra_gis.detect_crossings, networkx.read_graphml, osmnx.consolidate_intersections
            try:
                return getattr(importlib.import_module(head), attr, None)
            except ImportError:
                return None
        return next((getattr(m, attr) for m in modules if hasattr(m, attr)), None)

    bad, n = [], 0
    for page in DOCS[:-1]:  # not the model card's history
        text = re.sub(r"\s+", " ", page.read_text(encoding="utf-8"))
        for m in re.finditer(r"([A-Za-z_][\w.]*)\(([^()`]*(?:\([^()`]*\)[^()`]*)*)\)", text):
            keywords = re.findall(r"(?:^|,|\()\s*([a-z_]\w*)\s*=(?!=)", m.group(2))
            func = resolve(m.group(1)) if keywords else None
            if func is None:
                continue  # `con.create_function(...)`, `src.read_chip(...)`: not a module's function
            params = inspect.signature(func).parameters
            n += len(keywords)
            bad += [f"{page.name}: {m.group(1)}({k}=)" for k in keywords if k not in params]
    assert not bad, bad
    assert n >= 30


def test_the_xyz_example_lists_every_stats_key(tmp_path):
    from zebra_gis.imagery.xyz import XYZSource

    (code,) = _python_blocks(ROOT / "docs" / "xyz.md")
    comment = re.search(r"print\(src\.stats\)\s*#(.*?)```", code + "```", flags=re.S)
    assert comment is not None
    listed = re.findall(r"[a-z_]+", re.sub(r"\n\s*#", " ", comment.group(1)))
    (tmp_path / "18").mkdir()  # a local tile folder: nothing fetched
    with XYZSource(str(tmp_path / "{z}" / "{x}" / "{y}.png"), max_zoom=18) as src:
        assert listed == list(src.stats)
