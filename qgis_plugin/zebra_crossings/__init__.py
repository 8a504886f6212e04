"""QGIS plugin "Zebra Crossings": a Processing provider on top of the zebra_gis library.

QGIS calls :func:`classFactory` when the plugin is enabled. Nothing heavy is imported at module
import time: the plugin class (and, through it, QGIS's Processing classes) are imported only when
QGIS asks for it, and zebra_gis itself only when an algorithm runs.
"""


def classFactory(iface):  # noqa: N802 - name required by QGIS
    """Create the plugin instance (called by QGIS with its ``QgisInterface``, or None headless)."""
    from .plugin import ZebraCrossingsPlugin

    return ZebraCrossingsPlugin(iface)
