"""Exception hierarchy of zebra_gis.

Every error raised on purpose by the library derives from :class:`ZebraGisError` and
also from the builtin exception that fits, so callers can catch either::

    try:
        roads = zebra_gis.road_model_from_file("city.osm.pbf")
    except FileNotFoundError:          # builtin
        ...
    except zebra_gis.ZebraGisError:    # everything of ours
        ...

Messages name the problem *and* the fix, in one line, so that the CLI and the QGIS plugin can
show them as they are.
"""

from __future__ import annotations

__all__ = [
    "check_number",
    "ZebraGisError",
    "OptionError",
    "InputFileNotFoundError",
    "UnsupportedFormatError",
    "CorruptFileError",
    "OSMError",
    "EmptyAreaError",
    "CRSError",
    "ImageryError",
    "NoGeoreferenceError",
    "ServiceError",
    "exception_summary",
    "ModelError",
    "OutputExistsError",
    "OutputError",
    "Cancelled",
]


class ZebraGisError(Exception):
    """Root of all zebra_gis errors."""


class OptionError(ZebraGisError, ValueError):
    """An argument or option has a value the function cannot use (out of range, wrong type, unknown name)."""


class InputFileNotFoundError(ZebraGisError, FileNotFoundError):
    """An input path does not exist."""


class UnsupportedFormatError(ZebraGisError, ValueError):
    """A file has an extension / format the library cannot read."""


class CorruptFileError(ZebraGisError, ValueError):
    """A file exists but cannot be parsed."""


class OSMError(ZebraGisError, ValueError):
    """OpenStreetMap data could not be turned into a road model."""


class EmptyAreaError(ZebraGisError, ValueError):
    """The requested area holds no data (no roads, no overlap, empty bbox...)."""


class CRSError(ZebraGisError, ValueError):
    """A coordinate reference system is missing, unsuitable or inconsistent."""


class ImageryError(ZebraGisError, OSError):
    """Imagery could not be read."""


class NoGeoreferenceError(ImageryError):
    """A raster carries no CRS or no geotransform."""


class ServiceError(ZebraGisError, ConnectionError):
    """A network service (Overpass, a tile server) failed or is unreachable."""


class ModelError(ZebraGisError, RuntimeError):
    """A model file is missing, corrupt or lacks the metadata the runtime needs."""


class OutputExistsError(ZebraGisError, FileExistsError):
    """An output path exists and overwriting was not asked for."""


class OutputError(ZebraGisError, OSError):
    """An output could not be written."""


class Cancelled(ZebraGisError, RuntimeError):
    """Work was cancelled through a progress callback."""


def exception_summary(exc: BaseException, *, limit: int = 200, lines: int = 1) -> str:
    """The part of a library's exception that goes into one of our one-line messages.

    Parameters
    ----------
    exc : BaseException
        The exception; its ``strerror`` is used when it has one (OS errors).
    limit : int
        At most this many characters.
    lines : int
        Join this many non-blank lines of the message (some libraries put the useful part on the
        second line).

    Returns
    -------
    str
        One line: the first ``lines`` non-blank lines of the message, or the exception's type
        name when the message is empty or blank; a longer one is cut at a word and ends in "…".
    """
    text = str(getattr(exc, "strerror", None) or exc)
    found = [ln.strip() for ln in text.splitlines() if ln.strip()]
    out = " ".join(found[:max(1, lines)]) if found else type(exc).__name__
    if len(out) <= limit:
        return out
    cut = out[:max(1, limit - 1)]
    if " " in cut[limit // 2:]:  # end at a word, not inside one
        cut = cut[:cut.rindex(" ")]
    return cut.rstrip(" ,;:(") + "…"


def check_number(value: object, name: str, *, low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False, unit: str = "") -> float:
    """``value`` as a finite float within ``[low, high]`` (``low_open`` / ``high_open``: bound
    excluded), else an :class:`OptionError` naming ``name``, the range and what was given (NaN,
    ``pd.NA``, a string that is no number...)."""
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        x = float("nan")
    ok = x == x and x not in (float("inf"), float("-inf"))
    if ok and low is not None:
        ok = x > low if low_open else x >= low
    if ok and high is not None:
        ok = x < high if high_open else x <= high
    if not ok:
        lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
        hi = "" if high is None else f"{'<' if high_open else '<='} {high:g}"
        rng = " and ".join(p for p in (lo, hi) if p) or "finite"
        raise OptionError(f"{name} must be a number {rng}{' ' + unit if unit else ''}, got {value!r}")
    return x
