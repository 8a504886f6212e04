"""Writing one output file atomically: a temporary sibling moved into place, or nothing."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from zebra_gis.errors import OutputError, exception_summary

__all__ = ["write_atomically"]


def write_atomically(path: str | os.PathLike, write: Callable[[Path], object], *,
                     fix: str = "choose a writable path",
                     errors: tuple[type[BaseException], ...] = (OSError,)) -> Path:
    """Call ``write(tmp)`` for a temporary file beside ``path``, then move it onto ``path``.

    Parameters
    ----------
    path : path
        The file to write.
    write : callable
        Writes the content to the path it is given (which keeps ``path``'s suffix).
    fix : str, keyword-only
        The advice of the error message.
    errors : tuple of exception types, keyword-only
        Failures of ``write`` reported as :class:`~zebra_gis.errors.OutputError` (``OSError`` and, for
        writers that report I/O failures otherwise, e.g. torch's ``RuntimeError``).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputError
        When writing or moving fails; the temporary file is removed (on any exception) and ``path``
        is left as it was.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except errors as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {exception_summary(exc)}; {fix}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
