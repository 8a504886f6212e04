#!/usr/bin/env bash
# Install QGIS from Debian and prepare .venv-qgis: QGIS's Python (/usr/bin/python3) + zebra_gis.
#
# Usage: bash .ci/qgis_setup.sh        (idempotent; a second run takes seconds)
# Then:  QT_QPA_PLATFORM=offscreen .venv-qgis/bin/python -m pytest tests/qgis
#
# Why not the PyPI wheels of shapely/pyproj/rasterio/pyogrio: qgis_process and qgis are linked
# to Debian's GEOS/PROJ/GDAL, whose symbols then win over the wheels' bundled copies (wrong
# results, "double free" aborts). They are built from source against Debian's libraries
# (about 4 CPU-minutes on 2 cores). numpy stays Debian's 1.24 (QGIS's GDAL bindings need it).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=${ZEBRA_QGIS_VENV:-$ROOT/.venv-qgis}
t0=$(date +%s)

APT_PACKAGES=(qgis python3-qgis python3-venv python3-dev g++ libgeos-dev libproj-dev libgdal-dev proj-bin)
missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
    echo "qgis_setup: installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${APT_PACKAGES[@]}" >/dev/null
fi
echo "qgis_setup: $(QT_QPA_PLATFORM=offscreen qgis_process.bin --version 2>/dev/null | head -1) ($(($(date +%s) - t0)) s)"

if [ ! -x "$VENV/bin/python" ]; then
    /usr/bin/python3 -m venv --system-site-packages "$VENV"
fi
# Source builds against Debian's libraries. pyproj first, on its own: it needs Cython < 3.1
# (PIP_CONSTRAINT reaches the isolated build env), while rasterio/pyogrio need Cython 3.1.
PIP=("$VENV/bin/python" -m pip install -q --disable-pip-version-check -c "$ROOT/qgis_plugin/constraints-qgis.txt")
quiet() { { grep -v -e "is ignored: it is neither a file nor a directory" -e "^DEPRECATION: --no-binary" || true; }; }
PIP_CONSTRAINT="$ROOT/qgis_plugin/build-constraints-qgis.txt" PROJ_DIR=/usr \
    nice "${PIP[@]}" --no-binary pyproj "pyproj>=3.5,<3.7" 2>&1 | quiet
nice "${PIP[@]}" --no-binary shapely,pyproj,rasterio,pyogrio -e "$ROOT" pytest pytest-timeout 2>&1 | quiet

# Check: every geo library uses the same GEOS/PROJ/GDAL as QGIS, and numpy is Debian's.
QT_QPA_PLATFORM=offscreen "$VENV/bin/python" - <<'PY'
import subprocess
import numpy, pyogrio, pyproj, rasterio, shapely
import zebra_gis
from osgeo import gdal
from qgis.core import Qgis

def sys_version(cmd):
    return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()

problems = []
if not numpy.__file__.startswith("/usr/lib/python3/dist-packages"):
    problems.append(f"numpy {numpy.__version__} from {numpy.__file__} shadows Debian's numpy")
geos = sys_version(["geos-config", "--version"])
if shapely.geos_version_string != geos:
    problems.append(f"shapely uses GEOS {shapely.geos_version_string}, Debian has {geos}")
if rasterio.__gdal_version__ != gdal.__version__:
    problems.append(f"rasterio uses GDAL {rasterio.__gdal_version__}, QGIS uses {gdal.__version__}")
if pyogrio.__gdal_version_string__ != gdal.__version__:
    problems.append(f"pyogrio uses GDAL {pyogrio.__gdal_version_string__}, QGIS uses {gdal.__version__}")
proj = sys_version(["pkg-config", "--modversion", "proj"])
if pyproj.proj_version_str != proj:
    problems.append(f"pyproj uses PROJ {pyproj.proj_version_str}, Debian has {proj}")
print(f"qgis_setup: QGIS {Qgis.QGIS_VERSION}, zebra_gis {zebra_gis.__version__}, numpy {numpy.__version__}, "
      f"GEOS {geos}, PROJ {proj}, GDAL {gdal.__version__}")
if problems:
    raise SystemExit("qgis_setup: " + "; ".join(problems))
PY
echo "qgis_setup: ready in $(($(date +%s) - t0)) s"
