"""The QGIS plugin: its zip, and the QGIS test-suite (tests/qgis) run under QGIS's own Python.

QGIS's Python is Debian's /usr/bin/python3 with the venv ``.venv-qgis`` made by
``.ci/qgis_setup.sh``; the suites under ``tests/qgis`` run there as subprocesses. Without QGIS
they are skipped (set ``ZEBRA_REQUIRE_QGIS=1`` to make that a failure, as CI does after setup).
Another interpreter can be named with ``ZEBRA_QGIS_PYTHON``.
"""

from __future__ import annotations

import ast
import configparser
import importlib.util
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "qgis_plugin" / "zebra_crossings"
QGIS_PYTHON = Path(os.environ.get("ZEBRA_QGIS_PYTHON", ROOT / ".venv-qgis" / "bin" / "python"))


def _load_build_script():
    spec = importlib.util.spec_from_file_location(
        "build_qgis_plugin", ROOT / "scripts" / "build_qgis_plugin.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_build_script_makes_installable_zip(tmp_path):
    build = _load_build_script()
    meta = configparser.ConfigParser(interpolation=None)
    meta.read(PLUGIN / "metadata.txt", encoding="utf-8")
    version = meta["general"]["version"]
    target = build.build(tmp_path)
    assert target == tmp_path / f"zebra_crossings-{version}.zip"
    with zipfile.ZipFile(target) as zf:
        names = zf.namelist()
        sources = {n: zf.read(n).decode("utf-8") for n in names if n.endswith(".py")}
    assert all(n.startswith("zebra_crossings/") for n in names)
    for required in (
        "metadata.txt",
        "__init__.py",
        "plugin.py",
        "provider.py",
        "feedback.py",
        "icon.svg",
        "constraints-qgis.txt",
        "LICENSE",
    ):
        assert f"zebra_crossings/{required}" in names, required
    for alg in ("detect", "roads", "orientation", "verify", "export_osm"):
        assert f"zebra_crossings/algorithms/{alg}.py" in names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    expected = {
        p.relative_to(PLUGIN).as_posix()
        for p in PLUGIN.rglob("*.py")
        if "__pycache__" not in p.parts
    }
    assert {n.removeprefix("zebra_crossings/") for n in sources} == expected
    for name, text in sources.items():
        ast.parse(text, filename=name)  # valid Python
    # the zip is rebuilt in place (same name), not appended to
    assert build.build(tmp_path) == target and len(list(tmp_path.iterdir())) == 1


def test_class_factory_is_lazy():
    """``__init__`` imports nothing from QGIS at module level (QGIS imports it to read it)."""
    tree = ast.parse((PLUGIN / "__init__.py").read_text(encoding="utf-8"))
    top_imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert top_imports == []
    funcs = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert funcs == ["classFactory"]


def test_library_never_imports_qgis():
    offenders = []
    for path in (ROOT / "zebra_gis").rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        if re.search(
            r"^\s*(import qgis|from qgis\b|import processing|from processing\b)", text, re.M
        ):
            offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


def _qgis_python_or_skip() -> str:
    reason = None
    if not QGIS_PYTHON.exists():
        reason = f"QGIS's Python venv {QGIS_PYTHON} not found: run 'bash .ci/qgis_setup.sh' (installs QGIS)"
    else:
        probe = subprocess.run(
            [str(QGIS_PYTHON), "-c", "import qgis.core, zebra_gis"],
            capture_output=True,
            text=True,
            env={**os.environ, "QT_QPA_PLATFORM": "offscreen"},
            timeout=120,
        )
        if probe.returncode != 0:
            reason = f"QGIS or zebra_gis not importable from {QGIS_PYTHON}: {probe.stderr.strip().splitlines()[-1:]}"
    if reason:
        if os.environ.get("ZEBRA_REQUIRE_QGIS") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    return str(QGIS_PYTHON)


@pytest.mark.qgis
@pytest.mark.timeout(1200)  # above the subprocess's own 900 s, whose error names the suite
@pytest.mark.parametrize("suite", ["test_processing.py", "test_qgis_process.py"])
def test_qgis_suite(suite):
    python = _qgis_python_or_skip()
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    env.pop("PYTHONPATH", None)
    proc = subprocess.run(
        [python, "-m", "pytest", f"tests/qgis/{suite}", "-q", "-rs", "-p", "no:cacheprovider"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    output = proc.stdout + proc.stderr
    sys.stdout.write(output[-4000:])  # shown with -s / on failure
    assert proc.returncode == 0, (
        f"QGIS suite {suite} failed (exit {proc.returncode}):\n{output[-6000:]}"
    )
    assert re.search(r"\d+ passed", output), output[-2000:]
