"""Is the zebra_gis library importable from QGIS's Python? If not, say how to install it."""

import importlib
import os
import platform
import sys

#: Oldest zebra_gis release this plugin works with.
MIN_ZEBRA_GIS = "0.1.0"


def install_instructions(error=None):
    """A few lines telling the user how to install zebra_gis into *this* QGIS's Python."""
    system = platform.system()
    lines = ["The Python package 'zebra_gis' is not installed in QGIS's Python."]
    if error is not None:
        lines.append(f"(import failed: {error})")
    lines.append("Install it, then restart QGIS ('zebra_gis' below: the name once it is on PyPI, else the path "
                 "of a zebra_gis wheel or source checkout):")
    keep = _keep_numpy()
    if system == "Windows":
        lines.append("  Open the 'OSGeo4W Shell' (Start menu, QGIS folder) and run:")
        lines.append(f"    python -m pip install zebra_gis{keep}")
    elif system == "Darwin":
        lines.append("  In a terminal run (adjust the QGIS application path if needed):")
        lines.append(
            f"    /Applications/QGIS.app/Contents/MacOS/bin/python3 -m pip install zebra_gis{keep}"
        )
    else:
        constraints = _shipped("constraints-qgis.txt")
        lines.append("  In a terminal, with QGIS's Python (Debian/Ubuntu: /usr/bin/python3) run:")
        lines.append(
            "    sudo apt-get install python3-venv python3-dev g++ libgeos-dev libproj-dev "
            "libgdal-dev proj-bin"
        )
        lines.append("    /usr/bin/python3 -m venv --system-site-packages ~/.venv-qgis")
        lines.append(
            f"    PIP_CONSTRAINT={_shipped('build-constraints-qgis.txt')} PROJ_DIR=/usr "
            f"~/.venv-qgis/bin/python -m pip install -c {constraints} --no-binary pyproj "
            '"pyproj>=3.5,<3.7"'
        )
        lines.append(
            f"    ~/.venv-qgis/bin/python -m pip install -c {constraints} "
            "--no-binary shapely,pyproj,rasterio,pyogrio zebra_gis"
        )
        lines.append(
            "  then start QGIS with PYTHONPATH=$(~/.venv-qgis/bin/python -c "
            '"import site; print(site.getsitepackages()[0])")'
        )
        lines.append(
            "  (shapely, pyproj, rasterio and pyogrio are built from source so that they use the "
            "same GEOS/PROJ/GDAL as QGIS; the PyPI wheels crash inside QGIS on Linux)"
        )
    lines.append(
        "Keep numpy below 2 where QGIS's own GDAL bindings were built against numpy 1 "
        "(constraints-qgis.txt ships with the plugin). "
        f"This QGIS runs Python {sys.version.split()[0]} from {sys.prefix}."
    )
    return "\n".join(lines)


def _keep_numpy():
    """``' "numpy==X"'``, X the numpy of QGIS's Python ('' without one): the newest
    opencv-python-headless needs numpy 2, so a plain ``pip install zebra_gis`` replaced a numpy
    1.x under QGIS's own GDAL bindings (built against it); pinned, pip picks an opencv that fits."""
    try:
        version = importlib.import_module("numpy").__version__
    except Exception:  # noqa: BLE001 - no numpy, or a broken one: nothing to keep
        return ""
    return f' "numpy=={version}"'


def _shipped(name):
    """A pip constraints file shipped in the plugin zip (absolute path when it is there)."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), name)
    return path if os.path.exists(path) else name


def zebra_gis_error():
    """``None`` when zebra_gis imports and is recent enough, else a message saying what to do."""
    try:
        mod = importlib.import_module("zebra_gis")
    except Exception as exc:  # ImportError, or a binary mismatch (numpy ABI) raising anything
        return install_instructions(exc)
    version = getattr(mod, "__version__", "0")
    if _version_tuple(version) < _version_tuple(MIN_ZEBRA_GIS):
        return (
            f"zebra_gis {version} is too old for this plugin (needs >= {MIN_ZEBRA_GIS}); "
            f"upgrade it with: python -m pip install --upgrade zebra_gis{_keep_numpy()}"
        )
    return None


def require_zebra_gis():
    """Import zebra_gis or raise ``QgsProcessingException`` with the install instructions."""
    from qgis.core import QgsProcessingException

    message = zebra_gis_error()
    if message is not None:
        raise QgsProcessingException(message)
    return importlib.import_module("zebra_gis")


def _version_tuple(version):
    parts = []
    for piece in str(version).split("."):
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)
