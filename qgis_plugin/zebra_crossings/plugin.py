"""The plugin object QGIS creates: registers the Processing provider (GUI and headless)."""

from qgis.core import QgsApplication

from .provider import ZebraCrossingsProvider


class ZebraCrossingsPlugin:
    """Registers :class:`ZebraCrossingsProvider` with QGIS's processing registry.

    ``initProcessing`` is what ``qgis_process`` (headless) calls for plugins with
    ``hasProcessingProvider=yes``; the desktop calls ``initGui``, which calls it too.
    """

    def __init__(self, iface=None):
        self.iface = iface
        self.provider = None

    def initProcessing(self):  # noqa: N802 - QGIS API
        if self.provider is None:
            self.provider = ZebraCrossingsProvider()
            QgsApplication.processingRegistry().addProvider(self.provider)

    def initGui(self):  # noqa: N802 - QGIS API
        self.initProcessing()

    def unload(self):
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None
