"""Bridges between the zebra_gis library and QGIS Processing: progress/cancel and errors."""

import contextlib
import os
import traceback

from qgis.core import QgsProcessingException


class FeedbackProgress:
    """A zebra_gis progress callback ``progress(done, total, message) -> bool`` for a feedback.

    Each call sets the progress bar to ``100 * done / total`` and writes ``message`` to the log
    (once per distinct message, so that a loop reporting every item does not flood it). It
    returns ``not feedback.isCanceled()``: when the user presses Cancel the library gets ``False``
    and raises :class:`zebra_gis.errors.Cancelled`, which :func:`library_errors` turns into a
    :class:`QgsProcessingException`.
    """

    def __init__(self, feedback):
        self.feedback = feedback
        self._last_message = None

    def __call__(self, done, total, message=""):
        fb = self.feedback
        if fb is None:
            return True
        if total and total > 0:
            fb.setProgress(max(0.0, min(100.0, 100.0 * float(done) / float(total))))
        if message and message != self._last_message:
            fb.pushInfo(str(message))
            self._last_message = message
        return not fb.isCanceled()


def progress_callback(feedback):
    """The progress callback for ``feedback`` (see :class:`FeedbackProgress`)."""
    return FeedbackProgress(feedback)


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
        raise QgsProcessingException(str(exc)) from None
    except OSError as exc:  # a file-system error the library did not anticipate (permissions, a full disk)
        if feedback is not None and os.environ.get("ZEBRA_GIS_DEBUG"):
            feedback.reportError(traceback.format_exc())
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        raise QgsProcessingException(f"{exc.strerror or exc}{where}; check the path, its folder's permissions "
                                     "and free disk space") from None
