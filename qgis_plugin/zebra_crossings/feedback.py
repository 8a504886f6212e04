"""Bridges between the zebra_gis library and QGIS Processing: progress/cancel and errors."""

import contextlib
import logging
import os
import re
import traceback
import warnings

from qgis.core import QgsProcessingException


class FeedbackProgress:
    """A zebra_gis progress callback ``progress(done, total, message) -> bool`` for a feedback.

    The library reports each stage of a run (reading the OSM file, building the blocks, the
    chips...) from 0 to its total; the bar gives each of the ``stages`` an equal share, a stage
    starting where its fraction falls back, and never moves back (a run with more stages than
    expected stays in the last share). Each distinct ``message`` is written to the log once, so
    that a loop reporting every item does not flood it. It returns ``not feedback.isCanceled()``:
    when the user presses Cancel the library gets ``False`` and raises
    :class:`zebra_gis.errors.Cancelled`, which :func:`library_errors` turns into a
    :class:`QgsProcessingException`.
    """

    def __init__(self, feedback, stages=1):
        self.feedback = feedback
        self.stages = max(1, int(stages))
        self._last_message = None
        self._stage = 0
        self._fraction = 0.0
        self._percent = 0.0

    def __call__(self, done, total, message=""):
        fb = self.feedback
        if fb is None:
            return True
        if total and total > 0:
            fraction = max(0.0, min(1.0, float(done) / float(total)))
            if fraction < self._fraction - 1e-9 or (fraction == 0.0 and self._fraction >= 1.0):
                self._stage += 1  # a new stage starts from 0
            self._fraction = fraction
            share = 100.0 / self.stages
            percent = share * min(self._stage, self.stages - 1) + share * fraction
            self._percent = max(self._percent, min(100.0, percent))
            fb.setProgress(self._percent)
        if message and message != self._last_message:
            fb.pushInfo(str(message))
            self._last_message = message
        return not fb.isCanceled()

    def finish(self):
        """The bar at 100 % when the run is done (a last stage with nothing to do, such as
        orienting no detection, reports nothing)."""
        if self.feedback is not None and self._percent < 100.0:
            self._percent = 100.0
            self.feedback.setProgress(100.0)


def progress_callback(feedback, stages=1):
    """The progress callback for ``feedback`` (see :class:`FeedbackProgress`)."""
    return FeedbackProgress(feedback, stages)


class _FeedbackHandler(logging.Handler):
    """A logging handler writing records to the Processing log as warnings."""

    def __init__(self, push):
        super().__init__(logging.WARNING)
        self.push = push
        self.setFormatter(logging.Formatter("%(message)s"))

    def emit(self, record):
        try:
            self.push(qgis_wording(self.format(record)))
        except Exception:  # never let logging break a run
            pass


@contextlib.contextmanager
def library_warnings(feedback=None):
    """Forward the library's warnings to the Processing log while the block runs: records of the
    ``zebra_gis`` loggers at WARNING and above (a coarse orthophoto, a reprojected layer, tiles
    that failed...) and ``warnings.warn`` messages (otherwise only on the console)."""
    if feedback is None:
        yield
        return
    push = getattr(feedback, "pushWarning", None) or (lambda text: feedback.reportError(text, False))
    logger = logging.getLogger("zebra_gis")
    handler = _FeedbackHandler(push)
    level = logger.level
    logger.addHandler(handler)
    if logger.getEffectiveLevel() > logging.WARNING:
        logger.setLevel(logging.WARNING)
    shown = set()

    def show(message, category, *args, **kwargs):
        # each warning once; libraries' deprecation notices (136 of rasterio's "Use @ matmul" per
        # run) are for developers, not for the user's log
        text = str(message)
        if issubclass(category, (DeprecationWarning, PendingDeprecationWarning, FutureWarning)) or text in shown:
            return
        shown.add(text)
        push(qgis_wording(text))

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        try:
            yield
        finally:
            logger.removeHandler(handler)
            logger.setLevel(level)


#: The library's messages name command-line options; in QGIS they name the parameters.
_QGIS_WORDS = (
    # an option the library names in brackets: the parameter alone ("give the OSM file the detection
    # ran on (OSM)", not "(the OpenStreetMap file (OSM))")
    (re.compile(r"\((--osm FILE|--osm|--imagery|--bbox|--osm-margin|--overpass-url|--allow-synthetic|--detector"
                r"|--classifier)\)"),
     lambda m: "(" + m.group(1).split()[0][2:].replace("-", "_").upper() + ")"),
    (re.compile(r"--max-zoom \(max_zoom=\)|--max-zoom"), "the XYZ layer's maximum zoom (zmax)"),
    (re.compile(r"--mode corridors"), "MODE 'Along streets (corridors)'"),
    (re.compile(r"--osm-margin"), "the OSM margin (OSM_MARGIN)"),
    (re.compile(r"--bbox( W,S,E,N)?"), "the area of interest (BBOX)"),
    (re.compile(r"--imagery"), "the orthophoto (IMAGERY)"),
    (re.compile(r"--overpass-url"), "the Overpass API URL (OVERPASS_URL)"),
    (re.compile(r"--osm overpass"), "'Download the OpenStreetMap data from Overpass' (OVERPASS)"),
    (re.compile(r"--osm FILE|--osm(?![\w-])"), "the OpenStreetMap file (OSM)"),
    (re.compile(r"--(detector|classifier)\b"), lambda m: m.group(1).upper()),
    # a check box is ticked, not passed
    (re.compile(r"pass --allow-synthetic"), "tick 'Allow a run on synthetic imagery' (ALLOW_SYNTHETIC)"),
    (re.compile(r"--allow-synthetic"), "'Allow a run on synthetic imagery' (ALLOW_SYNTHETIC)"),
    (re.compile(r"run again with --overpass-refresh, or delete it"), "delete it (the plugin then downloads it again)"),
    # a value the library's range check refuses (zebra_gis.ranges: QGIS's bounds are inclusive, an
    # open one is checked when the algorithm runs)
    (re.compile(r"^(score_threshold|cls_threshold|osm_margin_m|tolerance_m|max_dist_m|threads)="),
     lambda m: {"osm_margin_m": "OSM_MARGIN", "tolerance_m": "TOLERANCE", "max_dist_m": "MAX_DIST"}.get(
         m.group(1), m.group(1).upper()) + "="),
)


def qgis_wording(text):
    """``text`` with the command-line options it names replaced by the Processing parameters."""
    for pattern, repl in _QGIS_WORDS:
        text = pattern.sub(repl, text)
    return text


@contextlib.contextmanager
def library_errors(feedback=None):
    """Turn zebra_gis errors into ``QgsProcessingException`` with the library's one-line message.

    Stray file-system errors (``OSError``: permissions, a full disk) become one line too.

    :class:`zebra_gis.errors.Cancelled` becomes "Cancelled: ..." (the library writes outputs
    atomically, so a cancelled run leaves no output file). With the environment variable
    ``ZEBRA_GIS_DEBUG=1`` the full traceback is also written to the log.
    """
    from zebra_gis.errors import Cancelled, ZebraGisError

    try:
        yield
    except Cancelled as exc:
        raise QgsProcessingException(f"Cancelled: {exc}") from None
    except ZebraGisError as exc:
        if feedback is not None and os.environ.get("ZEBRA_GIS_DEBUG"):
            feedback.reportError(traceback.format_exc())
        raise QgsProcessingException(qgis_wording(str(exc))) from None
    except OSError as exc:  # a file-system error the library did not anticipate (permissions, a full disk)
        if feedback is not None and os.environ.get("ZEBRA_GIS_DEBUG"):
            feedback.reportError(traceback.format_exc())
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        raise QgsProcessingException(f"{exc.strerror or exc}{where}; check the path, its folder's permissions "
                                     "and free disk space") from None
