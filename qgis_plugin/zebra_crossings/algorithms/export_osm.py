"""zebra_crossings:export_osm — a JOSM review file of the crossings OSM lacks (never uploads)."""

from qgis.core import (
    QgsProcessingOutputFile,
    QgsProcessingOutputNumber,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
)

from .base import OSM_FILE_FILTER, ZebraAlgorithm, library_range


class ExportOsmAlgorithm(ZebraAlgorithm):
    NAME = "export_osm"
    DISPLAY = "Export crossings for OSM review (JOSM)"
    STAGES = 3  # write_osm_review: reading the OSM file, placing the crossings, writing the review file
    HELP = (
        "Writes an OSM XML file for JOSM from the result GeoPackage of <i>Detect zebra crossings</i>: "
        "the verified crossings OSM does not have become <b>highway=crossing</b> nodes "
        "(crossing:markings=zebra) on the footway's junction with the road or inserted into the "
        "road way (one on each carriageway of a dual carriageway), and the mapped crossings that "
        "do not describe their markings get <b>crossing:markings=zebra</b>. Every proposal carries "
        "a <i>fixme</i>; the file is marked upload=\"false\" (JOSM asks before any upload) and starts with the review steps "
        "(download the current data in JOSM, merge this layer onto it, check each fixme against "
        "imagery). Nothing is uploaded.<br><br>"
        "It needs the OSM file the detection ran on, with object versions (an extract with "
        "metadata: osmium, Overpass 'out meta', JOSM). OSM data © OpenStreetMap contributors (ODbL)."
    )

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.add(
            QgsProcessingParameterFile(
                "INPUT", self.tr("Detection GeoPackage"), behavior=QgsProcessingParameterFile.File,
                fileFilter="GeoPackage (*.gpkg)",
            ),
            "The GeoPackage written by Detect zebra crossings (its crossings and run_info layers).",
        )
        self.add(
            QgsProcessingParameterFile(
                "OSM", self.tr("OpenStreetMap file (default: the run's)"), behavior=QgsProcessingParameterFile.File,
                fileFilter=OSM_FILE_FILTER, optional=True,
            ),
            "The OSM file with object versions the nodes and ways are taken from; empty: the one the "
            "detection ran on (its run_info).",
        )
        self.add(
            QgsProcessingParameterBoolean("MAPPED", self.tr("Add markings to mapped crossings"), defaultValue=True),
            "Also propose crossing:markings=zebra on OSM crossing nodes matched to a verified detection "
            "that do not describe their markings (the command line's --mapped / --no-mapped).",
        )
        self.add(
            QgsProcessingParameterNumber(
                "MAX_DIST", self.tr("Farthest from a road (m)"), type=QgsProcessingParameterNumber.Double,
                **library_range("MAX_DIST_M", default=15.0),
            ),
            "A crossing farther than this from every visible road way is not exported (--max-dist).",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterBoolean(
                "ALLOW_SYNTHETIC", self.tr("Allow a run on synthetic imagery"), defaultValue=False
            ),
            "A run on a zebra-gis synth render is refused: its crossings are invented. Allow it only to "
            "try the export (--allow-synthetic).",
            advanced=True,
        )
        self.add(
            QgsProcessingParameterFileDestination(
                "OUTPUT", self.tr("Review file"), fileFilter="OSM XML (*.osm *.osm.bz2 *.osm.gz)"
            ),
            "The .osm file to write (replaced if it exists); open it in JOSM and read the comment at its top.",
        )
        self.addOutput(QgsProcessingOutputFile("OUTPUT_FILE", self.tr("Review file")))
        for key, label in (("N_NEW", "New crossing nodes"), ("N_TAGGED", "Existing nodes made crossings"),
                           ("N_MARKED", "OSM crossings given crossing:markings=zebra")):
            self.addOutput(QgsProcessingOutputNumber(key, self.tr(label)))

    def run_library(self, parameters, context, feedback, progress):
        from zebra_gis.export.osm import review_summary, write_osm_review

        gpkg = self.parameterAsFile(parameters, "INPUT", context)
        osm = self.parameterAsFile(parameters, "OSM", context) or None
        output = self.parameterAsFileOutput(parameters, "OUTPUT", context)
        # the library's stages (STAGES): reading the OSM file, placing the crossings, writing the file;
        # Cancel stops it before the file is written (atomically: an existing one is left as it was)
        stats = write_osm_review(
            gpkg, output, osm=osm, overwrite=True,
            mapped=self.parameterAsBoolean(parameters, "MAPPED", context),
            allow_synthetic=self.parameterAsBoolean(parameters, "ALLOW_SYNTHETIC", context),
            max_dist_m=self.parameterAsDouble(parameters, "MAX_DIST", context),
            progress=progress,
        )
        feedback.pushInfo(review_summary(stats, output))
        return {"OUTPUT": output, "OUTPUT_FILE": output, "N_NEW": stats["nodes_new"],
                "N_TAGGED": stats["nodes_tagged"], "N_MARKED": stats["nodes_marked"]}
