"""Writing one output file atomically: a temporary sibling moved into place, or nothing."""

from __future__ import annotations

import contextlib
import errno
import glob
import logging
import os
import stat
import tempfile
import time
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

from zebra_gis.errors import OutputError, OutputExistsError, ZebraGisError, exception_summary

log = logging.getLogger(__name__)

__all__ = ["check_output_path", "is_special_file", "move_into_place", "note_written", "remove_temporary", "same_file",
           "write_atomically", "write_both", "write_together"]

T = TypeVar("T")

#: Extensions of formats other tools open by name, with what they call the format: an output
#: of another format under one of them is refused (a GeoPackage named ``x.shp``).
_FORMAT_NAMES = {
    ".gpkg": "GeoPackage", ".shp": "Shapefile", ".geojson": "GeoJSON", ".json": "JSON", ".csv": "CSV",
    ".kml": "KML", ".gml": "GML", ".fgb": "FlatGeobuf", ".sqlite": "SQLite", ".tif": "GeoTIFF",
    ".tiff": "GeoTIFF", ".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".osm": "OSM XML",
    ".pbf": "OSM PBF", ".osc": "osmChange", ".bz2": "bzip2", ".gz": "gzip", ".zip": "ZIP", ".graphml": "GraphML",
    ".onnx": "ONNX model", ".pt": "torch state (.pt)", ".pth": "torch state (.pt)",
}


def is_special_file(path: str | os.PathLike) -> bool:
    """True for an output that must be written into rather than replaced: an existing path that is
    neither a regular file nor a folder (``/dev/null``, a FIFO), any name directly in ``/dev``, under
    ``/dev/fd`` or under ``/proc`` (``/dev/stdout`` is a symlink to whatever stdout is, a redirected
    file included). A file in a real folder under ``/dev`` (``/dev/shm``, a tmpfs) is an ordinary
    output.

    Parameters
    ----------
    path : path
        The output path (need not exist; a missing or unreadable one is not special unless it is
        directly in ``/dev/``, or under ``/dev/fd/`` or ``/proc/``).

    Returns
    -------
    bool
    """
    p = Path(path)
    parts = p.absolute().parts
    # /dev/stdout, /dev/null, /dev/fd/1, /proc/self/fd/1; not a file in /dev/shm (a tmpfs folder)
    in_dev = parts[:2] == ("/", "dev") and (parts[2:3] == ("fd",) or (len(parts) == 3 and not p.is_dir()))
    if in_dev or parts[:2] == ("/", "proc"):
        return True
    try:
        mode = p.stat().st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """True when ``a`` and ``b`` name one file: the same path once resolved (``./x`` and ``x``,
    through symlinks), or two existing names of one file (a hard link; not told where the file
    system reports no file ids, ``st_ino`` 0).

    Parameters
    ----------
    a, b : path
        The two paths; either may not exist (then only their resolved paths are compared).

    Returns
    -------
    bool
    """
    pa, pb = Path(a), Path(b)
    if pa.resolve() == pb.resolve():
        return True
    try:
        sa, sb = pa.stat(), pb.stat()
    except OSError:  # either is missing
        return False
    # st_ino 0: the file system gives no file ids (some Windows network drives), every file the same
    return sa.st_ino != 0 and os.path.samestat(sa, sb)


#: Longest absolute path of a GeoPackage output, in bytes: GDAL's SQLite failed on a 2,023-byte
#: path after all the work (its temporary name and journal add 36 bytes).
MAX_GPKG_PATH_BYTES = 1984


#: Why a GeoPackage's file name may not hold ``;``: GDAL's vector drivers cut the name there
#: (writing ``run;1.gpkg`` made a file ``run``; reading it failed with "run: No such file"),
#: whereas a ``;`` in a folder name works.
SEMICOLON_NAME = ("GDAL, which reads and writes GeoPackages, cuts file names at ';' (it would write 'run' for "
                  "'run;1.gpkg'); rename the file without ';'")


def check_output_path(path: str | os.PathLike, *, overwrite: bool = True, option: str = "the output",
                      create_parent: bool = False, regular_file: bool = False,
                      suffixes: tuple[str, ...] = (),
                      inputs: Iterable[tuple[str, str | os.PathLike | None]] = ()) -> Path:
    """Check, before any work, that ``path`` can be written; raise a one-line error if not.

    Parameters
    ----------
    path : path
        The output file.
    overwrite : bool, keyword-only
        False: an existing ``path`` is an error (:class:`~zebra_gis.errors.OutputExistsError`).
    option : str, keyword-only
        How the message names the output (e.g. ``"--out"``).
    create_parent : bool, keyword-only
        Create a missing parent folder instead of refusing it.
    regular_file : bool, keyword-only
        The writer needs a regular file (a GeoPackage, a GeoTIFF): a device or pipe is refused.
        Otherwise such an output passes (it is written into, see :func:`write_atomically`).
    suffixes : tuple of str, keyword-only
        The extensions the format has (e.g. ``(".gpkg",)``): the extension of another known
        format (``.shp``, ``.geojson``, ``.tif``...) is an error (other tools go by it); an
        unknown one, or none, draws a warning (the file is written in the format all the same).
    inputs : iterable of (str, path), keyword-only
        The files the run reads, with how a message names them (``("the --osm input", path)``):
        ``path`` naming one of them is an error, before the input is read (and then replaced).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is False.
    OutputError
        ``path`` is a folder, its parent is missing (and not created) or is not a folder, the
        parent is not writable (tested by creating and removing a temporary file in it),
        ``path`` is one of ``inputs``, or a GeoPackage's path is longer than
        :data:`MAX_GPKG_PATH_BYTES` or its file name holds ``;`` (:data:`SEMICOLON_NAME`).
    """
    path = Path(path)
    for what, src in inputs:
        if src is not None and str(src) and same_file(path, src):
            raise OutputError(f"{option} {str(path)!r} is {what}: writing it would destroy the input "
                              f"(overwriting never covers that); choose another path")
    if path.is_dir():
        raise OutputError(f"{option} {str(path)!r} is a folder; give a file name")
    special = is_special_file(path)
    if suffixes and not special and not path.name.lower().endswith(tuple(x.lower() for x in suffixes)):
        ext = path.suffix.lower()
        if ext in _FORMAT_NAMES:
            what = _FORMAT_NAMES.get(suffixes[0].lower(), suffixes[0])
            stem = path.name
            while Path(stem).suffix.lower() in _FORMAT_NAMES:  # x.osm.gz -> x
                stem = Path(stem).stem
            raise OutputError(f"{option} {str(path)!r} has the extension of {_FORMAT_NAMES[ext]} files, but the "
                              f"output is {what}; name it {stem}{suffixes[0]} (and convert it afterwards if need be)")
        log.warning("%s %s does not end in %s, but that is what is written; other tools go by the extension",
                    option, path, " or ".join(suffixes))
    if special:
        if regular_file:
            raise OutputError(f"{option} {str(path)!r} is a device or pipe; this output must be a regular file "
                              "(GeoPackage, GeoTIFF): give a file path")
        return path  # written directly (see write_atomically)
    if path.exists() and not overwrite:
        raise OutputExistsError(f"{option} {str(path)!r} exists; pass --overwrite (overwrite=True) or choose another path")
    parent = path.parent
    bad = next((q for q in [parent, *parent.parents] if q.exists() and not q.is_dir()), None)
    if bad is not None:
        raise OutputError(f"cannot write {option} {str(path)!r}: {str(bad)!r} is a file, not a folder; choose another path")
    if not parent.exists():
        if not create_parent:
            raise OutputError(f"the folder of {option} {str(path)!r} does not exist; create {str(parent)!r} first")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the folder {str(parent)!r} of {option}: {exception_summary(exc)}; "
                              "choose a writable path") from None
    _check_writable(parent, option, path, prefix=f".{path.name[:40]}.")
    if path.suffix.lower() == ".gpkg" and ";" in path.name:
        raise OutputError(f"{option} {str(path)!r}: {SEMICOLON_NAME}")
    if path.suffix.lower() == ".gpkg" and len(os.fsencode(path.absolute())) > MAX_GPKG_PATH_BYTES:
        raise OutputError(f"{option} is {len(os.fsencode(path.absolute()))} bytes long with its folders; SQLite, "
                          f"which writes GeoPackages, opens paths of at most about {MAX_GPKG_PATH_BYTES} bytes: "
                          "choose a shorter path")
    return path


def check_output_folder(path: str | os.PathLike, *, option: str = "the output folder") -> Path:
    """Check, before any work, that the folder ``path`` exists and is writable or can be created.

    Raises
    ------
    OutputError
        ``path`` or one of its parents is a file, or the folder (or the nearest existing parent,
        for a folder still to be made) is not writable.
    """
    path = Path(path)
    bad = next((q for q in [path, *path.parents] if q.exists() and not q.is_dir()), None)
    if bad is not None:
        raise OutputError(f"cannot write {option} {str(path)!r}: {str(bad)!r} is a file, not a folder; "
                          "choose another folder")
    _check_writable(next(q for q in [path, *path.parents] if q.exists()), option, path, prefix=".zebra_gis.")
    return path


def _check_writable(folder: Path, option: str, path: Path, *, prefix: str) -> None:
    """Raise OutputError unless a file can be created in ``folder`` (made and removed at once)."""
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=prefix, suffix=".probe"):
            pass
    except OSError as exc:
        raise OutputError(f"cannot write {option} {str(path)!r}: the folder {str(folder)!r} is not writable "
                          f"({exception_summary(exc)}); check its permissions or choose another folder") from None


#: errno values of a file system that has no hard links (FAT, exFAT, some network shares)
_NO_LINKS = frozenset(e for e in (getattr(errno, n, None) for n in
                                  ("EPERM", "ENOTSUP", "EOPNOTSUPP", "ENOSYS", "EMLINK", "EXDEV", "EACCES")) if e)

#: Windows: :func:`os.rename` refuses an existing target (atomically, on NTFS, FAT, exFAT and
#: network shares alike), where ``CreateHardLinkW`` fails on FAT/exFAT/SMB with "Incorrect
#: function" (errno EINVAL); and a file another program holds open cannot be replaced. A module
#: attribute so that tests can simulate Windows.
_WINDOWS = os.name == "nt"

#: Pauses (s) between the tries of a move that Windows refused with "Access is denied" /
#: "being used by another process": a virus scanner or the search indexer opens a new file
#: for a moment.
_IN_USE_RETRIES_S = (0.05, 0.1, 0.2, 0.4, 0.8)


def move_into_place(tmp: str | os.PathLike, path: str | os.PathLike, *, overwrite: bool = True,
                    option: str = "the output") -> None:
    """Move the finished temporary file ``tmp`` onto ``path``; without ``overwrite``, never onto a
    file that is there.

    The check of :func:`check_output_path` comes before the work; another run writing the same
    path meanwhile (two batch jobs given one ``--out``) would otherwise be replaced silently, both
    runs reporting success. Without ``overwrite`` the move is a hard link, which fails when
    ``path`` exists (atomically, on every POSIX file system), then the temporary name is removed;
    where the file system has no hard links the existence is checked just before the move. A
    dangling symlink at ``path`` (no file, for :func:`check_output_path`) is replaced. On
    Windows it is :func:`os.rename`, which never replaces a file (on every file system).

    Parameters
    ----------
    tmp : path
        The complete temporary file, beside ``path``.
    path : path
        The output.
    overwrite : bool, keyword-only
        Replace an existing ``path`` (:func:`os.replace`).
    option : str, keyword-only
        How the message names the output.

    Raises
    ------
    OutputExistsError
        ``overwrite`` is False and ``path`` exists now (``tmp`` is left for the caller to remove).
    OutputError
        Windows refused to replace ``path`` (another program, QGIS typically, has it open), also
        after a few tries over 1.5 s.
    OSError
        The move failed.
    """
    if overwrite:
        _retry_in_use(os.replace, tmp, path, option)
        return
    if _WINDOWS:
        try:
            _retry_in_use(os.rename, tmp, path, option)
        except FileExistsError:
            _replace_dangling(tmp, path, option)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        _replace_dangling(tmp, path, option)
        return
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise
        if os.path.lexists(path):
            raise _appeared(path, option) from None
        os.replace(tmp, path)
        return
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def _replace_dangling(tmp: str | os.PathLike, path: str | os.PathLike, option: str) -> None:
    """``tmp`` onto ``path`` when ``path`` is a dangling symlink (no file for
    :func:`check_output_path`, and none another run wrote: the link is replaced, as
    :func:`os.replace` did before the hard-link move); otherwise the OutputExistsError."""
    if not (os.path.islink(path) and not os.path.exists(path)):
        raise _appeared(path, option) from None
    _retry_in_use(os.replace, tmp, path, option)


def _retry_in_use(move: Callable[[str | os.PathLike, str | os.PathLike], None], tmp: str | os.PathLike,
                  path: str | os.PathLike, option: str) -> None:
    """``move(tmp, path)``; on Windows a PermissionError is tried again a few times, then, when
    ``path`` exists, reported as an output another program has open."""
    for pause in (*(_IN_USE_RETRIES_S if _WINDOWS else ()), None):
        try:
            move(tmp, path)
            return
        except PermissionError as exc:
            if not _WINDOWS:
                raise
            if pause is None:
                if not os.path.exists(path):
                    raise
                raise OutputError(
                    f"cannot replace {option} {str(path)!r}: Windows refused ({exception_summary(exc)}) because "
                    "another program has it open (QGIS: remove its layers from the project, or close the project; "
                    "also a spreadsheet or viewer), or it is read-only; close it there and run again, or choose "
                    "another path (the existing file is unchanged)") from None
            time.sleep(pause)


def _appeared(path: str | os.PathLike, option: str) -> OutputExistsError:
    return OutputExistsError(f"{option} {str(path)!r} was created by another program while this run was writing it "
                             "(two runs given the same output?); it is left as it is: pass --overwrite "
                             "(overwrite=True) to replace it, or choose another path")


def write_atomically(path: str | os.PathLike, write: Callable[[Path], object], *,
                     fix: str = "choose a writable path",
                     errors: tuple[type[BaseException], ...] = (OSError,), overwrite: bool = True,
                     option: str = "the output") -> Path:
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
    overwrite : bool, keyword-only
        False: a ``path`` that another program created while ``write`` ran is left as it is and
        :class:`~zebra_gis.errors.OutputExistsError` raised (see :func:`move_into_place`).
    option : str, keyword-only
        How that message names the output.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputError
        When writing or moving fails; the temporary file is removed (on any exception) and ``path``
        is left as it was.
    OutputExistsError
        ``overwrite`` is False and ``path`` appeared meanwhile.

    Notes
    -----
    The temporary name is new at every call (not only per process), so that threads of one
    process writing the same path do not write into one temporary file.

    An existing ``path`` that is not a regular file (``/dev/stdout``, ``/dev/null``, a FIFO; see
    :func:`is_special_file`) is written directly: moving a file onto it would replace the device
    node. A symlink to a regular file stays a link: the file it points to is replaced.
    """
    path = Path(path)
    if is_special_file(path):  # /dev/stdout, /dev/null, a FIFO: write into it, never replace it
        try:
            write(path)
        except errors as exc:
            raise OutputError(f"cannot write {path}: {exception_summary(exc)}; {fix}") from None
        return path
    if path.is_symlink():  # keep the link: replace the file it points to
        path = path.resolve()
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    replaced = False
    try:
        write(tmp)
        move_into_place(tmp, path, overwrite=overwrite, option=option)
        replaced = True
    except (OutputExistsError, OutputError):  # (a file open in another program, on Windows)
        tmp.unlink(missing_ok=True)
        raise
    except errors as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {exception_summary(exc)}; {fix}") from None
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if replaced and isinstance(exc, KeyboardInterrupt):
            note_written(exc, path)
        raise
    return path


def _identity(path: str | os.PathLike) -> tuple[int, int, int, int] | None:
    """What tells a file moved onto ``path`` from the one that was there (None: no file)."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size


def note_written(exc: BaseException, *paths: str | os.PathLike) -> None:
    """Record on an exception (a Ctrl-C, typically) the outputs written in full before it, as
    ``exc.zebra_written``, so that the command line reports them instead of "nothing was written".

    Parameters
    ----------
    exc : BaseException
        The exception that interrupted the run; ``exc.zebra_written`` (a list of str) is extended,
        or created.
    *paths : path
        The outputs complete on disk; a path already recorded is not added again.
    """
    done = list(getattr(exc, "zebra_written", []))
    done += [str(p) for p in paths if str(p) not in done]
    exc.zebra_written = done  # type: ignore[attr-defined]


def write_both(first: str | os.PathLike, write_first: Callable[[], T], second: str | os.PathLike,
               write_second: Callable[[Path], object], *, what: str = "the second output",
               fix: str = "choose a writable path", overwrite: bool = True) -> T:
    """Write two outputs both or neither.

    ``write_second(tmp)`` writes ``second``'s content to a temporary file beside it, then
    ``write_first()`` writes ``first`` (atomically itself), and only then is the temporary file
    moved onto ``second``. A failure at any step leaves ``second`` as it was and removes the
    temporary file (with a GeoPackage's ``-journal``/``-wal`` files). A device or pipe as
    ``second`` is written into after ``write_first()`` (see :func:`write_atomically`).

    Parameters
    ----------
    first : path
        The first output, for the messages.
    write_first : callable
        Writes ``first``; its result is returned.
    second : path
        The second output.
    write_second : callable
        Writes ``second``'s content to the path it is given (which keeps ``second``'s suffix).
    what : str, keyword-only
        How messages name ``second`` (e.g. ``"the GraphML file"``).
    fix : str, keyword-only
        The advice when ``write_second`` fails.
    overwrite : bool, keyword-only
        False: a ``second`` that another program created meanwhile is left as it is
        (:class:`~zebra_gis.errors.OutputExistsError`, see :func:`move_into_place`; ``first`` is
        then written already, and the message says so).

    Raises
    ------
    OutputError
        When writing ``second`` or moving it into place fails (errors of ``write_first`` pass as
        they are).
    """
    second = Path(second)
    if is_special_file(second):
        out = write_first()
        write_atomically(second, write_second, fix=fix, overwrite=overwrite, option=what)
        return out
    tmp = second.with_name(f".{second.name}.{uuid.uuid4().hex[:8]}.tmp{second.suffix}")
    try:
        try:
            write_second(tmp)
        except OSError as exc:
            if isinstance(exc, ZebraGisError):
                raise
            raise OutputError(f"cannot write {what} {second}: {exception_summary(exc)}; {fix}") from None
        before = _identity(first)
        try:
            out = write_first()
            try:
                move_into_place(tmp, second, overwrite=overwrite, option=what)
            except OutputExistsError as exc:  # the pair is not written together: say which one is
                raise OutputExistsError(f"wrote {first}, but {exc}") from None
            except OutputError as exc:  # open in another program (Windows)
                raise OutputError(f"wrote {first}, but {exc}") from None
            except OSError as exc:
                raise OutputError(f"wrote {first} but could not move {what} into place at {second}: "
                                  f"{exception_summary(exc)}; check that folder's permissions") from None
        except KeyboardInterrupt as exc:
            # Ctrl-C after ``first`` was moved into place (write_first had not returned yet, or
            # the second move was next): finish the pair rather than leave a mismatched one
            if tmp.exists() and _identity(first) != before:
                try:
                    move_into_place(tmp, second, overwrite=overwrite, option=what)
                except OSError:
                    note_written(exc, first)   # the first is complete; the second is as it was
            if not tmp.exists():
                note_written(exc, first, second)
            raise
    finally:
        remove_temporary(tmp)
    return out


def remove_temporary(tmp: Path) -> None:
    """Remove a temporary output and its SQLite companions (``-journal``, ``-wal``, ``-shm``), if
    there; errors are ignored (never hide the error that made us clean up).

    Parameters
    ----------
    tmp : pathlib.Path
        The temporary file; the files beside it named ``tmp.name + "-*"`` go too.
    """
    try:
        found = [tmp, *tmp.parent.glob(glob.escape(tmp.name) + "-*")]  # a name with [ * ? is no pattern
    except OSError:  # the folder is not there or not readable: nothing was written into it
        return
    for p in found:
        try:
            p.unlink()
        except OSError:
            pass


def write_together(outputs: Iterable[tuple[Path, Callable[[Path], object], tuple[type[BaseException], ...]]], *,
                   folder: str | os.PathLike, fix: str = "choose a writable folder") -> None:
    """Write several files all or none: each to a temporary name beside it, then all moved into place.

    A failed write (full disk, read-only folder) or a Ctrl-C before the moves leaves every
    earlier file as it was and no temporary file; a Ctrl-C during the moves (microseconds)
    finishes them, and ``folder`` is reported written (:func:`note_written`).

    Parameters
    ----------
    outputs : iterable of (path, write, errors)
        ``write(tmp)`` writes the file's content to the path it is given; ``errors`` are the
        exceptions it raises on failure (turned into :class:`~zebra_gis.errors.OutputError`).
    folder : path, keyword-only
        Where the files go, for the messages.
    fix : str, keyword-only
        The advice when a write fails.
    """
    staged: list[tuple[Path, Path]] = []  # (temporary, final) of every file written so far
    try:
        for path, write, errors in outputs:
            if path.is_dir():
                raise OutputError(f"cannot write {path}: it is a folder; remove it or {fix}")
            tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
            staged.append((tmp, path))
            try:
                write(tmp)
            except errors as exc:
                raise OutputError(f"cannot write {path}: {exception_summary(exc)}; {fix}") from None
        moved = 0
        try:
            for tmp, final in staged:
                move_into_place(tmp, final, overwrite=True, option="the file")
                moved += 1
        except KeyboardInterrupt as exc:  # the moves take microseconds: finish the set
            for tmp, final in staged[moved:]:
                os.replace(tmp, final)
            note_written(exc, folder)
            raise
        except OutputError as exc:  # open in another program (Windows): say which were replaced
            done = f" ({', '.join(f.name for _, f in staged[:moved])} replaced already)" if moved else ""
            raise OutputError(f"{exc}{done}") from None
        except OSError as exc:
            raise OutputError(f"cannot move the files into {folder}: {exception_summary(exc)}; {fix}") from None
    finally:
        for tmp, _ in staged:
            remove_temporary(tmp)
