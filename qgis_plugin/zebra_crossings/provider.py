"""The Processing provider ``zebra_crossings``: lists the algorithms."""

import os

from qgis.core import Qgis, QgsMessageLog, QgsProcessingProvider
from qgis.PyQt.QtGui import QIcon

from .algorithms import ALGORITHMS
from .deps import zebra_gis_error

PROVIDER_ID = "zebra_crossings"
ICON_PATH = os.path.join(os.path.dirname(__file__), "icon.svg")


def plugin_version():
    """The plugin's version from metadata.txt (no QGIS call, works headless)."""
    path = os.path.join(os.path.dirname(__file__), "metadata.txt")
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("version="):
                return line.split("=", 1)[1].strip()
    return "0"


class ZebraCrossingsProvider(QgsProcessingProvider):
    """Algorithms: detect, roads, orientation, verify, export_osm (ids ``zebra_crossings:<name>``)."""

    def id(self):
        return PROVIDER_ID

    def name(self):
        return "Zebra crossings"

    def longName(self):  # noqa: N802 - QGIS API
        return f"Zebra crossings {plugin_version()} (zebra_gis)"

    def icon(self):
        return QIcon(ICON_PATH)

    def svgIconPath(self):  # noqa: N802 - QGIS API
        return ICON_PATH

    def load(self):
        # The algorithms are listed even without the library, so that running one explains how
        # to install it; the message log says so at once too.
        message = zebra_gis_error()
        if message is not None:
            QgsMessageLog.logMessage(message, "Zebra crossings", Qgis.Warning)
        self.refreshAlgorithms()
        return True

    def loadAlgorithms(self):  # noqa: N802 - QGIS API
        for cls in ALGORITHMS:
            self.addAlgorithm(cls())

    def supportedOutputVectorLayerExtensions(self):  # noqa: N802 - QGIS API
        # Outputs are written by the library as GeoPackages (with their QGIS styles).
        return ["gpkg"]

    def defaultVectorFileExtension(self, hasGeometry=True):  # noqa: N802,N803 - QGIS API
        return "gpkg"
