"""Progress reporting and cancellation shared by the CLI (tqdm) and QGIS (QgsProcessingFeedback).

Library functions accept ``progress: ProgressCallback | None``. A callback is called as
``progress(done, total, message)`` and returns ``False`` to ask for cancellation (any other return
value, ``None`` included, means go on). :func:`report` raises :class:`~zebra_gis.errors.Cancelled`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from zebra_gis.errors import Cancelled

__all__ = ["ProgressCallback", "check_progress", "report", "track"]

ProgressCallback = Callable[[int, int, str], "bool | None"]
T = TypeVar("T")


def report(progress: ProgressCallback | None, done: int, total: int, message: str = "") -> None:
    """Call ``progress`` and raise :class:`Cancelled` when it returns ``False``.

    Parameters
    ----------
    progress : ProgressCallback or None
        Called as ``progress(done, total, message)``; None reports nothing (and never cancels).
    done : int
        Units of work finished so far.
    total : int
        Units of work in all.
    message : str, optional
        What is being done, passed to the callback and named in the cancellation message.

    Raises
    ------
    Cancelled
        If ``progress`` returns ``False`` (any other return value, ``None`` included, goes on).
    InputTypeError
        If ``progress`` is not callable (:func:`check_progress`).
    """
    if progress is None:
        return
    check_progress(progress)  # for every function taking one, not "'int' object is not callable"
    if progress(done, total, message) is False:
        raise Cancelled(f"cancelled during: {message or 'work'}")


def check_progress(progress: object) -> None:
    """Raise :class:`~zebra_gis.errors.InputTypeError` unless ``progress`` is None or callable.

    Parameters
    ----------
    progress : object
        The ``progress`` argument of a public function.
    """
    if progress is not None and not callable(progress):
        from zebra_gis.errors import InputTypeError

        raise InputTypeError(f"progress must be a callable progress(done, total, message), "
                             f"got {type(progress).__name__}")


def track(
    items: Iterable[T], *, total: int, progress: ProgressCallback | None, message: str = ""
) -> Iterator[T]:
    """Iterate over ``items`` reporting progress after each one (and 0 before the first).

    Parameters
    ----------
    items : iterable
        The work items.
    total : int, keyword-only
        The number of items, passed to the callback as ``total`` (``items`` may be a generator).
    progress : ProgressCallback or None, keyword-only
        The callback (:func:`report`); None reports nothing.
    message : str, optional, keyword-only
        What is being done.

    Yields
    ------
    object
        Each item of ``items``; progress ``i`` is reported once the consumer asks for the next one.

    Raises
    ------
    Cancelled
        If the callback returns ``False``.
    """
    report(progress, 0, total, message)
    for i, item in enumerate(items, 1):
        yield item
        report(progress, i, total, message)
