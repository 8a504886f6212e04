"""Shared plumbing of the algorithms: naming, help, the zebra_gis import check, error mapping."""

import os

from qgis.core import (
    QgsProcessing,
    QgsProcessingAlgorithm,
    QgsProcessingException,
    QgsProcessingOutputVectorLayer,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFile,
    QgsProcessingParameterString,
)
from qgis.PyQt.QtCore import QCoreApplication
from qgis.PyQt.QtGui import QIcon

from ..deps import require_zebra_gis
from ..feedback import library_errors, library_warnings, progress_callback

ICON_PATH = os.path.join(os.path.dirname(os.path.dirname(__file__)), "icon.svg")

OSM_FILE_FILTER = (
    "OpenStreetMap files (*.osm *.osm.bz2 *.osm.gz *.osm.pbf *.pbf *.OSM *.PBF);;All files (*.*)"
)
GPKG_FILE_FILTER = "GeoPackage (*.gpkg *.GPKG)"

OSM_HELP = (
    "OpenStreetMap extract of the area: .osm, .osm.bz2, .osm.gz or .osm.pbf (e.g. from "
    "Geofabrik, the JOSM/Overpass export, or osmium extract). Clipped extracts are repaired. "
    "OSM data © OpenStreetMap contributors (ODbL)."
)
BBOX_HELP = (
    "Optional area of interest (any CRS; converted to WGS84). Only roads touching it are used. "
    "Leave empty for the whole file."
)


def library_range(name, default=None):
    """``minValue``, ``maxValue`` and ``defaultValue`` of a QgsProcessingParameterNumber for the
    library's shared option range ``name`` (``"SCORE_THRESHOLD"``: :mod:`zebra_gis.ranges`, which
    the command line reads too), so that QGIS and ``zebra-gis`` take the same values. QGIS's bounds
    are inclusive: a value on an open bound is refused by the library when the algorithm runs.

    Without a zebra_gis that has them (not installed yet, too old) only ``default`` is set (the
    range's own, repeated here; a test compares them): the algorithm cannot run then anyway, but
    QGIS checks the parameters first, and one without its default stopped it with "Incorrect
    parameter value" before the message that explains how to install zebra_gis.
    """
    try:
        from zebra_gis import ranges
    except ImportError:
        ranges = None
    r = getattr(ranges, name, None)
    if r is None:
        return {} if default is None else {"defaultValue": default}
    kwargs = {}
    if r.low is not None:
        kwargs["minValue"] = r.low
    if r.high is not None:
        kwargs["maxValue"] = r.high
    if r.default is not None:
        kwargs["defaultValue"] = r.default
    return kwargs


#: The ``network`` values of :meth:`ZebraAlgorithm.add_network_parameter`'s choices.
NETWORKS = ("drive", "drive_service")


class ZebraAlgorithm(QgsProcessingAlgorithm):
    """Base class: subclasses set ``NAME``/``DISPLAY``/``HELP`` and implement :meth:`run_library`.

    Algorithms are stateless: :meth:`processAlgorithm` reads parameters, makes one library call
    and returns outputs. zebra_gis is imported only when an algorithm runs, so the provider
    loads (and explains how to install the library) even when it is missing.
    """

    NAME = ""
    DISPLAY = ""
    HELP = ""
    #: Stages the library reports progress for, each 0..total (the bar's shares).
    STAGES = 1

    def tr(self, text):
        return QCoreApplication.translate("ZebraCrossings", text)

    def name(self):
        return self.NAME

    def displayName(self):  # noqa: N802 - QGIS API
        return self.tr(self.DISPLAY)

    def group(self):
        return ""

    def groupId(self):  # noqa: N802 - QGIS API
        return ""

    def shortHelpString(self):  # noqa: N802 - QGIS API
        return self.tr(self.HELP)

    def icon(self):
        return QIcon(ICON_PATH)

    def svgIconPath(self):  # noqa: N802 - QGIS API
        return ICON_PATH

    def createInstance(self):  # noqa: N802 - QGIS API
        return type(self)()

    # -- helpers -------------------------------------------------------------------------------

    def add(self, parameter, help_text, *, advanced=False):
        """Add ``parameter`` with its help text (tooltip / help panel)."""
        parameter.setHelp(self.tr(help_text))
        if advanced:
            parameter.setFlags(parameter.flags() | parameter.FlagAdvanced)
        self.addParameter(parameter)
        return parameter

    def add_layer_outputs(self, layers):
        """One vector-layer output per GeoPackage layer (``BLOCKS`` for ``blocks``...), so that a
        model can hand one layer to the next algorithm (the bare GeoPackage opens its first layer).

        ``layers`` maps layer names to their geometry kind: ``"point"``, ``"line"`` or ``"polygon"``.
        """
        kinds = {"point": QgsProcessing.TypeVectorPoint, "line": QgsProcessing.TypeVectorLine,
                 "polygon": QgsProcessing.TypeVectorPolygon}
        for name, kind in layers.items():
            self.addOutput(QgsProcessingOutputVectorLayer(
                name.upper(), self.tr(f"Layer {name}"), kinds[kind]))

    @staticmethod
    def layer_results(layers, uris):
        """The per-layer outputs of :meth:`add_layer_outputs`: ``{"BLOCKS": "out.gpkg|layername=blocks"}``."""
        return {name.upper(): uri for name, uri in zip(layers, uris, strict=True)}

    def add_osm_parameter(self, name="OSM", optional=False):
        return self.add(
            QgsProcessingParameterFile(
                name,
                self.tr("OpenStreetMap file"),
                behavior=QgsProcessingParameterFile.File,
                fileFilter=OSM_FILE_FILTER,
                optional=optional,
            ),
            OSM_HELP,
        )

    def add_overpass_parameters(self, *, grown_by_margin=False):
        """The OVERPASS choice (instead of an OSM file) and its OVERPASS_URL; see :meth:`osm_input`."""
        grown = " grown by the OSM margin" if grown_by_margin else ""
        needs = ("Needs the area of interest, or an orthophoto raster layer (its extent is used)"
                 if grown_by_margin else "Needs the area of interest")
        self.add(
            QgsProcessingParameterBoolean(
                "OVERPASS", self.tr("Download the OpenStreetMap data from Overpass"), defaultValue=False
            ),
            "Instead of an OpenStreetMap file: download the OSM data of the area of interest"
            f"{grown} from the Overpass API (at most 25 km²), once: it is kept in the per-user cache "
            "and a rerun over the same area sends no request (the command line's --osm overpass). "
            f"{needs}. OSM data © OpenStreetMap contributors (ODbL).",
        )
        self.add(
            QgsProcessingParameterString("OVERPASS_URL", self.tr("Overpass API URL"), optional=True),
            "The Overpass interpreter to ask (default https://overpass-api.de/api/interpreter); a "
            "private instance for many or large areas.",
            advanced=True,
        )

    def osm_input(self, parameters, context, feedback, bbox, *, margin_m=0.0, imagery=None):
        """The OSM file to read: the OSM parameter's, or the area's data downloaded from Overpass.

        ``bbox`` is the area of interest in WGS84 (W, S, E, N) or None (then the extent of a
        local ``imagery`` raster); ``margin_m`` grows it for the download (the OSM margin).
        """
        path = self.parameterAsFile(parameters, "OSM", context)
        if not self.parameterAsBoolean(parameters, "OVERPASS", context):
            if not path:
                raise QgsProcessingException(
                    "Give an OpenStreetMap file (OSM), or tick 'Download the OpenStreetMap data from "
                    "Overpass' with an area of interest (BBOX)."
                )
            return path
        if path:
            raise QgsProcessingException(
                "Give either an OpenStreetMap file (OSM) or 'Download the OpenStreetMap data from "
                "Overpass', not both."
            )
        if bbox is None and imagery is None:
            raise QgsProcessingException(
                "'Download the OpenStreetMap data from Overpass' needs an area of interest (BBOX): "
                "the area whose OSM data to download."
            )
        from zebra_gis.overpass import osm_file_from_overpass, overpass_area

        area = overpass_area(bbox, imagery=imagery, margin_m=margin_m)
        url = (self.parameterAsString(parameters, "OVERPASS_URL", context) or "").strip() or None
        feedback.pushInfo("OpenStreetMap data of the area from Overpass (cached after the first run)")
        path = osm_file_from_overpass(
            area, endpoint=url, margin_note=f"--osm-margin of {margin_m:g} m" if margin_m else ""
        )
        feedback.pushInfo(f"OSM data: {path}")
        return str(path)

    def add_network_parameter(self, name="NETWORK", note=""):
        """Which OSM ways are streets (the command line's ``--network``; see :meth:`network`);
        ``note`` ends the help text."""
        return self.add(
            QgsProcessingParameterEnum(
                name,
                self.tr("Streets"),
                options=[self.tr("Public streets (no service roads)"), self.tr("Streets and service roads")],
                defaultValue=0,
            ),
            "Which OSM ways are streets: public streets (the command line's --network drive), or also "
            "service roads (drive_service: crossings at car park entrances, campus and hospital roads)."
            + (f" {note}" if note else ""),
            advanced=True,
        )

    def network(self, parameters, context, name="NETWORK"):
        """The library's ``network`` for the choice of :meth:`add_network_parameter`."""
        return NETWORKS[self.parameterAsEnum(parameters, name, context)]

    # -- execution -----------------------------------------------------------------------------

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802 - QGIS API
        require_zebra_gis()
        progress = progress_callback(feedback, self.stages(parameters))
        with library_errors(feedback), library_warnings(feedback):
            results = self.run_library(parameters, context, feedback, progress)
        progress.finish()
        return results

    def stages(self, parameters):
        """Stages the library reports progress for in this run (:attr:`STAGES` by default)."""
        return self.STAGES

    def run_library(self, parameters, context, feedback, progress):
        raise NotImplementedError

    @staticmethod
    def check_cancelled(feedback):
        """Raise ``Cancelled`` (mapped to a processing error) when the user cancelled."""
        if feedback is not None and feedback.isCanceled():
            from zebra_gis.errors import Cancelled

            raise Cancelled("cancelled before writing the output")
