#!/usr/bin/env python3
"""Build the installable QGIS plugin zip: ``dist/zebra_crossings-<version>.zip``.

The zip holds one folder, ``zebra_crossings/`` (what QGIS's "Install from ZIP" expects): the
plugin sources, metadata and icon, plus ``constraints-qgis.txt`` and ``build-constraints-qgis.txt`` (the pip
constraints for QGIS's Python). Caches and compiled files are left out. The version comes from ``metadata.txt``.

Usage::

    python scripts/build_qgis_plugin.py [--out-dir dist]
"""

from __future__ import annotations

import argparse
import configparser
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PLUGIN_DIR = ROOT / "qgis_plugin" / "zebra_crossings"
EXTRA_FILES = {
    ROOT / "qgis_plugin" / "constraints-qgis.txt": "constraints-qgis.txt",
    ROOT / "qgis_plugin" / "build-constraints-qgis.txt": "build-constraints-qgis.txt",
    ROOT / "LICENSE": "LICENSE",  # the plugin repository asks for one in the zip
}
EXCLUDED_DIRS = {"__pycache__", ".pytest_cache", ".ruff_cache"}
EXCLUDED_SUFFIXES = {".pyc", ".pyo", ".orig", ".rej", ".swp"}


def plugin_version(plugin_dir: Path = PLUGIN_DIR) -> str:
    """The ``version`` of ``metadata.txt``."""
    meta = configparser.ConfigParser(interpolation=None)
    meta.read(plugin_dir / "metadata.txt", encoding="utf-8")
    return meta["general"]["version"].strip()


def plugin_files(plugin_dir: Path = PLUGIN_DIR) -> list[Path]:
    """The files that go into the zip, sorted."""
    files = []
    for path in sorted(plugin_dir.rglob("*")):
        rel = path.relative_to(plugin_dir)
        if path.is_dir() or any(
            part in EXCLUDED_DIRS or part.startswith(".") for part in rel.parts
        ):
            continue
        if path.suffix in EXCLUDED_SUFFIXES:
            continue
        files.append(path)
    return files


def build(out_dir: Path = ROOT / "dist") -> Path:
    """Write the zip (replacing an older one of the same version) and return its path."""
    version = plugin_version()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"zebra_crossings-{version}.zip"
    tmp = target.with_suffix(".zip.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for path in plugin_files():
            zf.write(path, f"zebra_crossings/{path.relative_to(PLUGIN_DIR).as_posix()}")
        for path, name in EXTRA_FILES.items():
            zf.write(path, f"zebra_crossings/{name}")
    tmp.replace(target)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out-dir", type=Path, default=ROOT / "dist", help="output folder (default: dist/)"
    )
    args = parser.parse_args(argv)
    target = build(args.out_dir)
    with zipfile.ZipFile(target) as zf:
        n = len(zf.namelist())
    print(f"{target} ({n} files, {target.stat().st_size / 1024:.1f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
