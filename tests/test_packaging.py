"""The wheel a user installs: what it carries, and that the demo finds its data from it."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _git_files() -> list[str]:
    """The files git keeps, as they are now (no .venv, runs/...)."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, check=True).stdout
    return [rel for rel in filter(None, files.decode().split("\0")) if (ROOT / rel).is_file()]


@pytest.fixture(scope="module")
def sdist(tmp_path_factory) -> Path:
    """The source archive, built (as ``python -m build`` does) from a copy of the tracked files."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout (the sdist is built from its tracked files)")
    src = tmp_path_factory.mktemp("src")
    for rel in _git_files():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel)
    out = tmp_path_factory.mktemp("sdist")
    code = f"from setuptools import build_meta; print(build_meta.build_sdist({str(out)!r}))"
    r = subprocess.run([sys.executable, "-c", code], cwd=src, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (tgz,) = out.glob("zebra_gis-*.tar.gz")
    return tgz


@pytest.fixture(scope="module")
def wheel(sdist, tmp_path_factory) -> Path:
    """The wheel, built from the unpacked sdist (as ``python -m build`` and ``pip install`` of an
    sdist do): a file that MANIFEST.in leaves out of the sdist is missing from this wheel too."""
    unpacked = tmp_path_factory.mktemp("unpacked")
    with tarfile.open(sdist) as tar:
        tar.extractall(unpacked, filter="data")
    (src,) = unpacked.iterdir()
    # what an earlier build of this checkout left behind: a module since deleted from zebra_gis/
    stale = src / "build" / "lib" / "zebra_gis" / "_deleted_module.py"
    stale.parent.mkdir(parents=True)
    stale.write_text("X = 1\n")
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "-w", str(out), str(src)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (whl,) = out.glob("zebra_gis-*.whl")
    return whl


def test_the_sdist_carries_every_tracked_file(sdist):
    """Every file git keeps is in the source archive (docs/verification.csv, which docs/pipeline.md
    names, was not: MANIFEST.in took only docs/*.md and *.png)."""
    with tarfile.open(sdist) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    missing = sorted(set(_git_files()) - names - {".gitignore"})
    assert missing == []
    assert {"PKG-INFO", "qgis_plugin/zebra_crossings/metadata.txt", "scripts/build_qgis_plugin.py",
            "docs/verification.csv", "sample_data/paris_sample_ortho.tif"} <= names
    assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".aux.xml"))]


def test_the_wheel_carries_models_styles_sample_data_and_licence(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for need in ("zebra_gis/models/detector.onnx", "zebra_gis/models/classifier.onnx", "zebra_gis/styles/crossings.qml",
                 "zebra_gis/sample_data/paris_sample.osm.bz2", "zebra_gis/sample_data/paris_sample_ortho.tif",
                 "zebra_gis/sample_data/paris_sample_labels.gpkg", "zebra_gis/sample_data/README.md",
                 "zebra_gis/__main__.py", "zebra_gis/py.typed"):  # py.typed: type checkers read the hints
        assert need in names, need
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert not any(n.startswith(("tests/", "sample_data/", "qgis_plugin/", "benchmarks/")) for n in names)
    # only the sources as they are: not a module an earlier build in the same checkout left in build/lib
    assert "zebra_gis/_deleted_module.py" not in names
    assert sorted(n for n in names if n.endswith(".py")) == sorted(
        p.relative_to(ROOT).as_posix() for p in (ROOT / "zebra_gis").rglob("*.py") if "__pycache__" not in p.parts)
    z = zipfile.ZipFile(wheel)
    for name in ("paris_sample.osm.bz2", "paris_sample_ortho.tif", "paris_sample_labels.gpkg"):
        assert z.read(f"zebra_gis/sample_data/{name}") == (ROOT / "sample_data" / name).read_bytes()
    meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert "License-Expression: MIT" in meta and "Requires-Dist: matplotlib" in meta
    assert "Requires-Dist: torch" in meta and 'extra == "train"' in meta  # torch only with [train]
    assert "© OpenStreetMap contributors" in z.read("zebra_gis/sample_data/README.md").decode()


def test_an_installed_wheel_finds_its_sample_data(wheel, tmp_path):
    """Outside a source checkout the demo reads the wheel's copy (it said "sample data not found")."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = "import zebra_gis.demo as d; print(d.sample_dir()); print(sorted(d.sample_paths()))"
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == [str(site / "zebra_gis" / "sample_data"), "['labels', 'ortho', 'osm']"]


def test_the_command_line_starts_without_the_heavy_libraries():
    """`zebra-gis --version` / `--help` load neither geopandas, rasterio, osmnx, onnxruntime nor
    torch (they took a second before the first word; the synth options pulled in the renderer)."""
    code = ("import sys, zebra_gis.cli, zebra_gis.synth\n"
            "heavy = [m for m in ('geopandas', 'rasterio', 'osmnx', 'onnxruntime', 'torch', 'cv2', 'matplotlib') "
            "if m in sys.modules]\n"
            "print(heavy)\n"
            "from zebra_gis.synth import render_scene\n"
            "print(render_scene.__module__, 'geopandas' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["[]", "zebra_gis.synth.ortho True"]


# metadata.txt fields the QGIS plugin repository (plugins.qgis.org) requires of an upload
QGIS_REPOSITORY_FIELDS = ("name", "qgisMinimumVersion", "description", "about", "version", "author", "email",
                          "repository", "tracker", "homepage")


def test_one_version_everywhere_and_the_plugin_zip_has_the_repository_fields(wheel, tmp_path):
    """pyproject, ``__version__``, the wheel, the plugin's metadata.txt (in the zip) agree; the plugin
    asks for no newer library than this one; its changelog names every algorithm (export_osm was
    missing from it)."""
    import configparser
    import importlib.util
    import re
    import tomllib

    import zebra_gis

    version = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
    assert version == zebra_gis.__version__
    assert wheel.name == f"zebra_gis-{version}-py3-none-any.whl"
    meta = zipfile.ZipFile(wheel).read(f"zebra_gis-{version}.dist-info/METADATA").decode()
    assert f"\nVersion: {version}\n" in meta

    spec = importlib.util.spec_from_file_location("build_qgis_plugin", ROOT / "scripts" / "build_qgis_plugin.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    target = build.build(tmp_path)
    assert target.name == f"zebra_crossings-{version}.zip"
    plugin = configparser.ConfigParser(interpolation=None)
    plugin.read_string(zipfile.ZipFile(target).read("zebra_crossings/metadata.txt").decode("utf-8"))
    general = plugin["general"]
    assert [f for f in QGIS_REPOSITORY_FIELDS if not general.get(f, "").strip()] == []
    assert general["version"] == version
    assert re.fullmatch(r"3\.\d+", general["qgisMinimumVersion"])
    assert (build.PLUGIN_DIR / general["icon"]).is_file()
    assert "© OpenStreetMap contributors (ODbL)" in general["about"]

    deps = (build.PLUGIN_DIR / "deps.py").read_text(encoding="utf-8")
    (minimum,) = re.findall(r'^MIN_ZEBRA_GIS = "([\d.]+)"$', deps, flags=re.M)
    assert tuple(map(int, minimum.split("."))) <= tuple(map(int, version.split(".")))

    algorithms = sorted(p.stem for p in (build.PLUGIN_DIR / "algorithms").glob("*.py")
                        if p.stem not in ("__init__", "base"))
    assert algorithms == ["detect", "export_osm", "orientation", "roads", "verify"]
    assert [a for a in algorithms if a not in general["changelog"]] == []


def test_no_library_module_outside_training_imports_torch_or_qgis():
    """Every module but ``zebra_gis.training`` imports without torch, onnx, onnxscript or QGIS (a user
    without the [train] extra runs the demo); ``import zebra_gis`` loads only the error classes."""
    code = ("import sys, pkgutil, importlib, zebra_gis\n"
            "print(sorted(m for m in sys.modules if m.startswith('zebra_gis')))\n"
            "names = [m.name for m in pkgutil.walk_packages(zebra_gis.__path__, 'zebra_gis.')\n"
            "         if not m.name.startswith('zebra_gis.training')]\n"
            "for name in names: importlib.import_module(name)\n"
            "print(len(names), [m for m in ('torch', 'onnx', 'onnxscript', 'qgis', 'PyQt5', 'processing') "
            "if m in sys.modules])\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    light, imported = r.stdout.splitlines()
    assert light == "['zebra_gis', 'zebra_gis.errors']"
    n, heavy = imported.split(" ", 1)
    assert int(n) >= 40 and heavy == "[]"


def test_a_build_into_the_sources_leaves_them(sdist, tmp_path):
    """``setup.py build_py --build-lib .`` (the build directory the source tree itself): the clean
    start of build_py removed zebra_gis/ whole (every module, then 'package directory 'zebra_gis' does
    not exist'); it leaves the sources as they are."""
    with tarfile.open(sdist) as tar:
        tar.extractall(tmp_path, filter="data")
    (src,) = tmp_path.iterdir()
    before = sorted(p.relative_to(src).as_posix() for p in (src / "zebra_gis").rglob("*.py"))
    r = subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", "."], cwd=src,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    after = sorted(p.relative_to(src).as_posix() for p in (src / "zebra_gis").rglob("*.py"))
    assert len(before) > 40 and after == before
