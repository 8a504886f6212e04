"""Command-line interface: ``zebra-gis COMMAND``.

Each command is a thin shell: parse options, call one library function, print a summary.
Library errors (:class:`~zebra_gis.errors.ZebraGisError`) are shown as one line on stderr with
exit status 1; no traceback unless ``--debug`` is given.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from zebra_gis import __version__
from zebra_gis import ranges as _ranges
from zebra_gis.errors import ZebraGisError

log = logging.getLogger(__name__)


class FiniteRange(click.FloatRange):
    """``click.FloatRange`` that also refuses NaN and infinities (``nan`` passes every bound
    check: ``--threshold nan`` gave no detection and a GeoJSON with ``NaN`` in it)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        rv = super().convert(value, param, ctx)
        if rv is not None and not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return rv

    def _describe_range(self) -> str:
        return "finite" if self.min is None and self.max is None else super()._describe_range()


def _range_type(r: _ranges.NumberRange) -> click.ParamType:
    """The click type of a shared option range (:mod:`zebra_gis.ranges`, which QGIS reads too)."""
    if r.integer:
        return click.IntRange(None if r.low is None else int(r.low), None if r.high is None else int(r.high),
                              min_open=r.low_open, max_open=r.high_open)
    return FiniteRange(r.low, r.high, min_open=r.low_open, max_open=r.high_open)


def _parse_bbox(ctx: click.Context, param: click.Parameter, value: str | None):
    """Parse ``W,S,E,N`` (degrees, EPSG:4326) into a tuple of floats (checked as the library checks
    a bbox: :func:`zebra_gis.osm.as_bbox`)."""
    if value is None:
        return None
    from zebra_gis.osm import as_bbox

    try:
        parts = tuple(float(v) for v in value.replace(" ", "").split(","))
    except ValueError:
        raise click.BadParameter("expected W,S,E,N as four numbers, e.g. 2.35,48.86,2.36,48.87") from None
    if len(parts) != 4:
        raise click.BadParameter("expected four numbers W,S,E,N, e.g. 2.35,48.86,2.36,48.87")
    try:
        return as_bbox(parts)
    except ZebraGisError as exc:
        raise click.BadParameter(str(exc)) from None


class TqdmProgress:
    """A progress callback drawing a tqdm bar per message (the CLI's :data:`ProgressCallback`).

    With ``lines=True`` (stderr is no terminal: a log file, a pipe, cron) it logs a line at INFO
    instead, when a stage starts, at every tenth of it and when it ends (shown with ``-v``).
    """

    def __init__(self, enabled: bool = True, *, lines: bool = False) -> None:
        self.enabled = enabled
        self.lines = lines
        self._bar: Any = None  # a tqdm bar (tqdm ships no type information)
        self._msg: str | None = None
        self._decile = -1

    def __call__(self, done: int, total: int, message: str = "") -> bool:
        if not self.enabled:
            return True
        if self.lines:
            decile = 10 if total <= 0 else min(10, 10 * done // total)
            if message != self._msg or decile > self._decile:
                log.info("%s: %d of %d (%d %%)", message or "working", done, total,
                         100 if total <= 0 else 100 * done // total)
                self._msg, self._decile = message, decile
            return True
        from tqdm import tqdm

        if self._bar is None or message != self._msg:
            self.close()
            self._bar = tqdm(total=total, desc=message or None, unit="", leave=False, file=sys.stderr)
            self._msg = message
        self._bar.total = total
        self._bar.n = done
        self._bar.refresh()
        if done >= total:
            self.close()
        return True

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


#: --tta of the commands that run the models (detect, detect-image, evaluate)
_tta_option = click.option(
    "--tta", type=click.Choice(["1", "2", "4", "8"]), default=None,
    callback=lambda _ctx, _param, value: None if value is None else int(value),
    help="Test-time augmentation views of both models (default: their metadata, 4 for the shipped "
         "detector); fewer = faster, a little less precise.")


def _cap_threads(ctx: click.Context, param: click.Parameter, value: int) -> int:
    """A --threads given caps OpenCV's pool too (it takes every core the machine shows: a container
    limited to one CPU of a 64-core host ran 64 OpenCV threads); left out, OpenCV keeps its own."""
    from click.core import ParameterSource

    if ctx.get_parameter_source(param.name) is not ParameterSource.DEFAULT:
        import cv2

        cv2.setNumThreads(value)
    return value


#: --threads of the commands that compute (detect, detect-image, evaluate, training)
_threads_option = click.option(
    "--threads", type=_range_type(_ranges.THREADS), default=_ranges.THREADS.default, show_default=True,
    callback=_cap_threads,
    help="CPU threads of onnxruntime (and torch when training); given, it caps OpenCV's too.")


#: Optional modules and the extra that installs them.
_EXTRAS = {"torch": "train", "onnx": "train", "onnxscript": "train"}


#: What a name that is not UTF-8 is told (before the work, and where one inside a folder fails).
_NOT_UTF8 = "is not valid UTF-8; GDAL and SQLite need UTF-8 names: rename it (e.g. convmv -f latin1 -t utf-8)"


def _shown_name(text: str) -> str:
    """``text`` (a file name decoded by Python with surrogate escapes) with its bad bytes as ``\\xNN``."""
    import os

    return os.fsencode(text).decode("utf-8", "backslashreplace")


def _not_utf8_argument(ctx: click.Context, kwargs: dict[str, Any]) -> str | None:
    """The message for the first path or text option that is not valid UTF-8 (a Latin-1 file name
    on a UTF-8 system, as SMB and NFS mounts and old archives have), else None."""
    import os

    labels = {p.name: p.opts[0] if isinstance(p, click.Option) else p.human_readable_name
              for p in ctx.command.params}
    for name, value in kwargs.items():
        for v in value if isinstance(value, (list, tuple)) else (value,):
            if isinstance(v, (str, os.PathLike)):
                text = os.fspath(v)
                if isinstance(text, str):
                    try:
                        text.encode("utf-8")
                    except UnicodeEncodeError:
                        return f"{labels.get(name, name)} {_shown_name(text)} {_NOT_UTF8}, or use a link with a UTF-8 name"
    return None


def command_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Turn library errors into a one-line message and exit status 1."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        ctx = click.get_current_context()
        debug = bool(ctx.find_root().params.get("debug"))
        bad = _not_utf8_argument(ctx, kwargs)
        if bad:  # before the work: GDAL and SQLite failed on it at the end (a traceback)
            click.echo(f"Error: {bad}", err=True)
            ctx.exit(1)
        try:
            return func(*args, **kwargs)
        except ZebraGisError as exc:
            if debug:
                raise
            click.echo(f"Error: {exc}", err=True)
            ctx.exit(1)
        except ModuleNotFoundError as exc:  # an optional dependency (the [train] extra) not installed
            extra = _EXTRAS.get((exc.name or "").split(".")[0])
            if debug or extra is None:
                raise
            click.echo(f"Error: this command needs {exc.name}, which is not installed; install the [{extra}] extra: "
                       f"pip install \"zebra_gis[{extra}]\" (or pip install -e \".[{extra}]\" in a source checkout)",
                       err=True)
            ctx.exit(1)
        except BrokenPipeError:  # the reader of stdout went away (| head): exit quietly, as `cat` does
            _silence_stdout()
            ctx.exit(141)
        except KeyboardInterrupt as exc:
            done = getattr(exc, "zebra_written", None)
            try:  # (after SIGHUP the terminal may be gone: writing to it fails)
                if done:  # the interrupt came as the outputs were moved into place: they are complete
                    click.echo(f"Error: interrupted after {' and '.join(done)} had been written in full.", err=True)
                else:
                    click.echo("Error: interrupted; no output file was replaced.", err=True)
            except OSError:
                pass
            ctx.exit(128 + int(getattr(exc, "signum", 2)))  # 130 for Ctrl-C, 143 for SIGTERM
        except UnicodeError as exc:  # e.g. a file name inside a given folder that is not UTF-8
            if debug:
                raise
            if (isinstance(exc, UnicodeEncodeError) and isinstance(exc.object, str)
                    and exc.encoding.replace("-", "").lower() == "utf8" and "surrogate" in exc.reason):
                click.echo(f"Error: {_shown_name(exc.object)} {_NOT_UTF8}", err=True)
            elif isinstance(exc, UnicodeEncodeError):  # e.g. "Poznań" into a cp1252 console or file
                click.echo(f"Error: cannot write {exc.object[exc.start:exc.end]!r} in {exc.encoding}; set "
                           "PYTHONIOENCODING=utf-8 (or a UTF-8 locale)", err=True)
            else:
                click.echo(f"Error: text that is not valid UTF-8 ({str(exc)[:100]}); check the encoding of the "
                           "input files (--debug shows where)", err=True)
            ctx.exit(1)
        except OSError as exc:  # a file-system error the library did not anticipate: one line, not a traceback
            if debug:
                raise
            from zebra_gis.errors import exception_summary

            where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
            click.echo(f"Error: {exception_summary(exc)}{where}; check the path, its folder's permissions and "
                       "free disk space (--debug shows the traceback)", err=True)
            ctx.exit(1)

    return wrapper


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="zebra-gis")
@click.option("-v", "--verbose", count=True,
              help="More log output (-v info, -vv debug); without a terminal, -v also logs progress lines.")
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bars.")
@click.pass_context
def main(ctx: click.Context, verbose: int, debug: bool, quiet: bool) -> None:
    """Find zebra crossings and their orientations in orthophotos using OpenStreetMap."""
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    ctx.ensure_object(dict)
    _tolerant_stdout()
    tty = sys.stderr.isatty()
    # no terminal: no bars; with -v, a progress line per tenth of each stage in the log instead
    ctx.obj["progress"] = TqdmProgress(enabled=not quiet and (tty or verbose > 0), lines=not tty)


def _tolerant_stdout() -> None:
    """Let stdout write what its encoding lacks as ``\\u0144`` (as Python's stderr does) where it is
    not UTF-8: a summary line naming "Poznań" into a cp1252 file or pipe (Windows, output
    redirected) failed with exit status 1 after the outputs had been written."""
    out = sys.stdout
    encoding = str(getattr(out, "encoding", None) or "").replace("-", "").replace("_", "").lower()
    if encoding in ("utf8", "utf8sig") or not hasattr(out, "reconfigure"):
        return
    try:
        out.reconfigure(errors="backslashreplace")
    except (AttributeError, ValueError, OSError):  # a stream that cannot be reconfigured: as it was
        pass


# --- commands are added below; keep each one a few lines calling one library function ---

def _overpass_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """``--overpass-url`` and ``--overpass-refresh`` (with ``--osm overpass``)."""
    func = click.option("--overpass-refresh", is_flag=True,
                        help="With --osm overpass: download again, even when the cache has the area.")(func)
    return click.option(
        "--overpass-url", default=None,
        help="With --osm overpass: the Overpass interpreter to ask (default https://overpass-api.de/api/interpreter)."
    )(func)


def _osm_input(osm_path: str, bbox, overpass_url: str | None, refresh: bool, *, margin_m: float = 0.0,
               imagery: str | None = None) -> str:
    """``--osm``'s file; for ``--osm overpass`` the OSM data of ``--bbox`` (else of a local
    ``--imagery`` raster's extent), grown by ``margin_m``, downloaded once from Overpass into the
    cache (its path)."""
    if osm_path.lower() != "overpass":
        if overpass_url or refresh:
            raise click.UsageError("--overpass-url and --overpass-refresh go with --osm overpass")
        return osm_path
    from zebra_gis.errors import OptionError
    from zebra_gis.overpass import osm_file_from_overpass, overpass_area

    try:
        area = overpass_area(bbox, imagery=imagery, margin_m=margin_m)
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None
    return str(osm_file_from_overpass(area, endpoint=overpass_url, refresh=refresh,
                                      margin_note=f"--osm-margin of {margin_m:g} m" if margin_m > 0 else ""))


NETWORK_OPTION = click.option(
    "--network", type=click.Choice(["drive", "drive_service"]), default="drive", show_default=True,
    help="Streets of the road model: drive leaves service roads out, drive_service keeps them "
         "(crossings at car park entrances, campus and hospital access roads).")


@main.command("roads")
@click.option("--osm", "osm_path", required=True, type=click.Path(dir_okay=False),
              help="OSM file (.osm, .osm.bz2, .osm.gz, .osm.pbf), or 'overpass': download the --bbox from Overpass "
                   "(once; kept in the cache).")
@click.option("--bbox", callback=_parse_bbox, help="Clip to W,S,E,N (degrees); complete ways touching it are kept.")
@_overpass_options
@click.option("--tolerance", default=_ranges.TOLERANCE_M.default, show_default=True, type=_range_type(_ranges.TOLERANCE_M),
              help="Intersection consolidation tolerance (m).")
@NETWORK_OPTION
@click.option("--crs", "out_crs", default="EPSG:4326", show_default=True, help="Output CRS; 'utm' keeps the model's metric CRS.")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output GeoPackage.")
@click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")
@click.pass_context
@command_errors
def roads_command(ctx: click.Context, osm_path: str, bbox, overpass_url: str | None, overpass_refresh: bool,
                  tolerance: float, network: str, out_crs: str, out: str, overwrite: bool) -> None:
    """Build the road model (roads, intersections, blocks, OSM crossings) and write a GeoPackage."""
    import time

    from zebra_gis.export.atomic import check_output_path
    from zebra_gis.roads import export_road_model, output_crs, road_model_from_file

    t0 = time.perf_counter()
    check_output_path(out, overwrite=overwrite, option="--out", regular_file=True, suffixes=(".gpkg",),
                      inputs=[("the --osm input", osm_path)])
    output_crs(out_crs)  # a CRS the layers cannot be written in is refused before the OSM is read
    osm_path = _osm_input(osm_path, bbox, overpass_url, overpass_refresh)
    model = road_model_from_file(osm_path, bbox=bbox, tolerance_m=tolerance, network=network,
                                 progress=ctx.obj["progress"])
    path = export_road_model(model, out, crs=out_crs, overwrite=overwrite, run_info={"command": "roads", "osm": str(Path(osm_path).resolve()), "bbox": bbox})
    s = model.stats
    click.echo(
        f"{path}: {s['roads']} roads, {s['intersections']} intersections, {s['blocks']} blocks, "
        f"{s['osm_crossings']} OSM crossings ({s['osm_crossing_nodes']} nodes + {s['osm_crossing_ways']} ways, "
        f"{s['zebra_crossings']} zebra); repaired ways: {s['osm_ways_trimmed']} trimmed, "
        f"{s['osm_ways_split']} split, {s['osm_ways_dropped']} dropped; layers in {s['output_crs']} "
        f"(computed in {model.crs.name}); {time.perf_counter() - t0:.1f} s"
    )


def _run_inputs(*, osm: str | None = None, imagery: str | None = None, detector: str | None = None,
                classifier: str | None = None) -> list[tuple[str, str]]:
    """The files a run reads, named for :func:`~zebra_gis.export.atomic.check_output_path`'s
    ``inputs`` (an orthophoto's tiles one by one)."""
    from zebra_gis.imagery.mosaic import imagery_files, is_mosaic_spec

    out = [("the --osm input", osm), ("the --detector model", detector), ("the --classifier model", classifier)]
    what = "a tile of the --imagery" if imagery is not None and is_mosaic_spec(imagery) else "the --imagery input"
    out += [(what, f) for f in imagery_files(imagery)]
    return [(what, p) for what, p in out if p is not None]


@main.command("detect")
@click.option("--osm", "osm_path", required=True, type=click.Path(dir_okay=False),
              help="OSM file (.osm, .osm.bz2, .osm.gz, .osm.pbf), or 'overpass': download --bbox (or a GeoTIFF "
                   "--imagery's extent) and --osm-margin around it from Overpass, once.")
@_overpass_options
@click.option("--imagery", required=True, help="Georeferenced raster (GeoTIFF/COG); a folder, a quoted glob ('tiles/*.tif') of an "
              "orthophoto's tiles, joined seamlessly; or an XYZ URL template ({z}/{x}/{y}).")
@click.option("--bbox", callback=_parse_bbox, help="Limit to W,S,E,N (degrees).")
@click.option("--osm-margin", "osm_margin", default=f"{_ranges.OSM_MARGIN_M.default:g}", show_default=True,
              help="Use the OSM data within this many metres of --bbox, or without it of a raster covering "
                   "< 0.5 degrees (fast on city extracts; streets on the edge keep their blocks on both sides "
                   "for the location check); 'all' reads the whole file.")
@click.option("--mode", type=click.Choice(["intersections", "corridors"]), default="intersections", show_default=True,
              help="intersections: a chip around each intersection (the paper); corridors: chips along every road.")
@NETWORK_OPTION
@click.option("--crs", "out_crs", default="EPSG:4326", show_default=True, help="Output CRS; 'utm' keeps the metric CRS.")
@click.option("--chip-size", type=FiniteRange(20, 500), default=None,
              help="Chip side in metres, 20 to 500 (default 72 intersections / 64 corridors; corridors: 32 or more).")
@click.option("--score-threshold", type=_range_type(_ranges.SCORE_THRESHOLD), default=None,
              help="Detector score threshold (model default).")
@click.option("--cls-threshold", type=_range_type(_ranges.CLS_THRESHOLD), default=None,
              help="Classifier probability threshold (default: the classifier's own, 0.5 for the shipped one).")
@click.option("--rule", type=click.Choice(["both", "classifier", "location", "either"]), default="both", show_default=True,
              help="How 'verified' follows from the classifier and the location check.")
@click.option("--location-rule", type=click.Choice(["sides", "paper"]), default="sides", show_default=True,
              help="paper: the paper's Algorithm 1 alone (on the street, two distinct blocks within a road width); "
                   "sides also accepts dead ends, divided roads and streets along the edge of the OSM data.")
@click.option("--orientation", "orientation_method", type=click.Choice(["default", "linescan"]), default="default", show_default=True)
@click.option("--detector", type=click.Path(dir_okay=False), default=None,
              help="Detector ONNX (default: shipped), e.g. one written by train-detector.")
@click.option("--classifier", type=click.Path(dir_okay=False), default=None,
              help="Classifier ONNX (default: shipped), e.g. one written by train-classifier.")
@_threads_option
@_tta_option
@click.option("--graphml", type=click.Path(dir_okay=False), default=None, help="Also write the pedestrian graph (GraphML).")
@click.option("--max-tiles", type=click.IntRange(1), default=256, show_default=True,
              help="XYZ imagery: most tiles one chip may request (guards against huge downloads).")
@click.option("--tile-cache", type=click.Path(file_okay=False), default=None,
              help="XYZ imagery: tile cache folder, one per tile service (default: per-user cache per service; a "
                   "second run sends no request).")
@click.option("--tile-cache-max-mb", type=FiniteRange(0, None), default=None,
              help="XYZ imagery: size bound of the tile cache in MB, least recently used tiles removed first "
                   "(default: 1024 for the per-user cache, none for a --tile-cache folder; 0: no bound).")
@click.option("--user-agent", default=None, help="XYZ imagery: User-Agent sent to the tile server.")
@click.option("--attribution", default=None, help="Imagery attribution recorded in run_info and the layers' descriptions (default: the "
              "tile folder's attribution.txt, a GeoTIFF's copyright tag).")
@click.option("--max-zoom", type=click.IntRange(0, 30), default=None,
              help="XYZ imagery: highest zoom the service has (default 19 for a URL, a warning says when finer "
                   "would help; a folder's own).")
@click.option("--tile-size", type=click.Choice(["256", "512"]), default=None,
              help="XYZ imagery: pixels per tile side (512: @2x / retina tiles) [default: 256].")
@click.option("--subdomains", default=None, help="XYZ imagery: the {s} values, comma-separated (default a,b,c).")
@click.option("--timeout", "timeout_s", type=FiniteRange(1, 600), default=None,
              help="XYZ imagery: seconds to wait for a tile (default 10).")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output GeoPackage.")
@click.option("--overwrite", is_flag=True, help="Replace OUT (and the --graphml file) if they exist.")
@click.pass_context
@command_errors
def detect_command(ctx, osm_path, overpass_url, overpass_refresh, imagery, bbox, osm_margin, mode, network, out_crs, chip_size, score_threshold, cls_threshold, rule,
                   location_rule, orientation_method, detector, classifier, threads, tta, graphml, max_tiles, tile_cache, tile_cache_max_mb, user_agent,
                   attribution, max_zoom, tile_size, subdomains, timeout_s, out, overwrite) -> None:
    """Detect, verify and orient zebra crossings; write the GeoPackage layers."""

    from zebra_gis.export.atomic import check_output_path, same_file
    from zebra_gis.imagery.xyz import is_tile_folder, is_xyz_template, open_xyz, subdomain_list
    from zebra_gis.pipeline import detect_crossings, write_result

    if osm_margin.strip().lower() in ("all", "none"):
        margin = None
    else:
        try:
            margin = float(osm_margin)
        except ValueError:
            margin = float("nan")
        if margin not in _ranges.OSM_MARGIN_M:
            r = _ranges.OSM_MARGIN_M
            raise click.BadParameter(f"{osm_margin!r} is neither metres ({r.low:g} to {r.high:g}) nor 'all'",
                                     param_hint="--osm-margin")
    if subdomains is not None:  # before any download ("a,,b": a one-line error, not a silent "a")
        subdomains = subdomain_list(subdomains, option="--subdomains")
    # before minutes of work: both outputs can be written, and neither is an input
    inputs = _run_inputs(osm=osm_path, imagery=imagery, detector=detector, classifier=classifier)
    check_output_path(out, overwrite=overwrite, option="--out", regular_file=True, suffixes=(".gpkg",),
                      inputs=inputs)
    if graphml is not None:
        if same_file(graphml, out):
            raise click.BadParameter("must differ from --out", param_hint="--graphml")
        check_output_path(graphml, overwrite=overwrite, option="--graphml", create_parent=True, suffixes=(".graphml",),
                          inputs=inputs)
    osm_path = _osm_input(osm_path, bbox, overpass_url, overpass_refresh, margin_m=margin or 0.0, imagery=imagery)
    if is_xyz_template(imagery) or is_tile_folder(imagery):
        opts = {"max_tiles": max_tiles, "cache_dir": tile_cache, "cache_max_mb": tile_cache_max_mb, "user_agent": user_agent,
                "attribution": attribution, "max_zoom": max_zoom, "timeout_s": timeout_s,
                "tile_size": None if tile_size is None else int(tile_size),
                "subdomains": subdomains}
        imagery = open_xyz(imagery, **{k: v for k, v in opts.items() if v is not None})
    # an XYZ source is closed at the end, also on Ctrl-C / SIGTERM: the download threads stop retrying
    # at once (its __exit__ cuts the cache to its bound unless interrupted)
    with imagery if hasattr(imagery, "__exit__") else contextlib.nullcontext():
        res = detect_crossings(
            osm=osm_path, imagery=imagery, mode=mode, network=network, bbox=bbox, osm_margin_m=margin,
            crs=None if out_crs.lower() in ("utm", "metric", "model") else out_crs,
            chip_size_m=chip_size, score_threshold=score_threshold, cls_threshold=cls_threshold, rule=rule,
            location_rule=location_rule, orientation_method=orientation_method, detector=detector, classifier=classifier,
            threads=threads, tta=tta, attribution=attribution, progress=ctx.obj["progress"],
        )
    write_result(res, out, overwrite=overwrite, graphml=graphml)
    click.echo(f"{out}: {res.summary()}")


@main.command("demo")
@click.option("--out", default="demo.gpkg", show_default=True, type=click.Path(dir_okay=False),
              help="Output GeoPackage (replaced if it exists).")
@click.option("--mode", type=click.Choice(["intersections", "corridors"]), default="corridors", show_default=True)
@click.pass_context
@command_errors
def demo_command(ctx, out, mode) -> None:
    """Run the whole pipeline on the embedded sample data and score it against its ground truth."""
    from zebra_gis.demo import run_demo
    from zebra_gis.export.atomic import check_output_path

    check_output_path(out, overwrite=True, option="--out", regular_file=True, suffixes=(".gpkg",))
    summary = run_demo(out, mode=mode, progress=ctx.obj["progress"])
    click.echo(summary)


@main.command("export-osm")
@click.argument("gpkg", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="JOSM review file (.osm; .osm.bz2 / .osm.gz are compressed).")
@click.option("--osm", "osm_path", default=None, type=click.Path(dir_okay=False),
              help="The OSM file the detection ran on (default: recorded in the GeoPackage).")
@click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")
@click.option("--mapped/--no-mapped", default=True, show_default=True,
              help="Also propose crossing:markings=zebra on the OSM crossings found that lack it.")
@click.option("--allow-synthetic", is_flag=True,
              help="Export a run on a zebra-gis synth render (its crossings are not on the ground; to test only).")
@click.option("--max-dist", "max_dist_m", type=_range_type(_ranges.MAX_DIST_M), default=_ranges.MAX_DIST_M.default,
              show_default=True,
              help="A crossing farther than this (m) from every visible road way is skipped, not proposed.")
@click.pass_context
@command_errors
def export_osm_command(ctx, gpkg, out, osm_path, overwrite, mapped, allow_synthetic, max_dist_m) -> None:
    """Write verified crossings missing from OSM as a JOSM review file (never uploads)."""
    from zebra_gis.export.osm import review_summary, write_osm_review

    s = write_osm_review(gpkg, out, osm=osm_path, overwrite=overwrite, mapped=mapped, allow_synthetic=allow_synthetic,
                         max_dist_m=max_dist_m, progress=ctx.obj["progress"])
    click.echo(review_summary(s, out))


def _synth_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """Shared options of ``synth`` and ``synth-patches`` (one ``--no-X`` per degradation)."""
    from zebra_gis.synth.options import DEGRADATION_FLAGS

    for flag in reversed(DEGRADATION_FLAGS):
        name = flag.replace("_", "-")
        func = click.option(f"--{name}/--no-{name}", flag, default=True, show_default=True,
                            help=f"Degradation: {flag.replace('_', ' ')}.")(func)
    func = click.option("--negatives/--no-negatives", default=True, show_default=True,
                        help="Draw hard negatives (stop lines, bays, hatching, bicycle crossings, tracks...).")(func)
    func = click.option("--arm-crossings", type=FiniteRange(0, 1), default=0.35, show_default=True,
                        help="Share of intersection arms without an OSM crossing that get a zebra.")(func)
    func = click.option("--diagonal-share", type=FiniteRange(0, 1), default=0.15, show_default=True,
                        help="Share of crossings drawn skewed (up to ±35°).")(func)
    func = click.option("--driving-side", type=click.Choice(["right", "left"]), default="right", show_default=True,
                        help="Side vehicles drive on: stop lines and lane arrows go on the incoming half "
                             "(left: Singapore, Japan, UK, Australia, India...).")(func)
    func = click.option("--sun-azimuth", type=FiniteRange(), default=None, help="Sun azimuth in degrees (default: random).")(func)
    func = click.option("--sun-elevation", type=FiniteRange(5, 90), default=None,
                        help="Sun elevation in degrees (default: random 35–62).")(func)
    return func


def _make_synth_options(kw: dict):
    from zebra_gis.synth.options import DEGRADATION_FLAGS, SynthOptions

    return SynthOptions(arm_crossings=kw["arm_crossings"], diagonal_share=kw["diagonal_share"],
                        negatives=kw["negatives"], sun_azimuth_deg=kw["sun_azimuth"],
                        sun_elevation_deg=kw["sun_elevation"], driving_side=kw["driving_side"], **{f: kw[f] for f in DEGRADATION_FLAGS})


@main.command("synth")
@click.option("--osm", "osm_path", required=True, type=click.Path(dir_okay=False), help="OSM extract (.osm/.osm.bz2/.osm.gz/.osm.pbf).")
@click.option("--bbox", callback=_parse_bbox, default=None, help="W,S,E,N in degrees (default: whole extract).")
@click.option("--gsd", type=FiniteRange(0.03, 0.50), default=0.10, show_default=True,
              help="Metres per pixel (0.03 drone to 0.50 satellite; the detector works at 0.05-0.25).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output orthophoto (.tif, COG).")
@click.option("--labels", required=True, type=click.Path(dir_okay=False), help="Output labels GeoPackage.")
@click.option("--compress", type=click.Choice(["jpeg", "deflate"]), default="jpeg", show_default=True)
@click.option("--overwrite", is_flag=True, help="Replace existing outputs.")
@_synth_options
@click.pass_context
@command_errors
def synth_command(ctx, osm_path, bbox, gsd, seed, out, labels, compress, overwrite, **kw) -> None:
    """Render a synthetic orthophoto of real OSM streets with exact zebra-crossing labels."""
    from zebra_gis.export.atomic import check_output_path, same_file
    from zebra_gis.synth import render_scene, write_scene

    if same_file(out, labels):
        raise click.BadParameter("must differ from --out", param_hint="--labels")
    for path, opt, sfx in ((out, "--out", (".tif", ".tiff")), (labels, "--labels", (".gpkg",))):  # before the rendering
        check_output_path(path, overwrite=overwrite, option=opt, regular_file=True, suffixes=sfx,
                          inputs=[("the --osm input", osm_path)])
    scene = render_scene(osm_path, bbox=bbox, gsd=gsd, seed=seed, options=_make_synth_options(kw),
                         progress=ctx.obj["progress"])
    write_scene(scene, out, labels, compress=compress, overwrite=overwrite)
    md = scene.metadata
    click.echo(f"{out}: {md['width']}x{md['height']} px at {gsd} m/px ({md['crs']}); {labels}: "
               f"{md['n_crossings']} crossings, {md['n_negatives']} negatives")


@main.command("synth-patches")
@click.option("--osm", "osm_path", required=True, type=click.Path(dir_okay=False), help="OSM extract (.osm/.osm.bz2/.osm.gz/.osm.pbf).")
@click.option("--bbox", callback=_parse_bbox, default=None, help="W,S,E,N in degrees (default: whole extract).")
@click.option("--n", "n", type=click.IntRange(1), default=1000, show_default=True, help="Number of patches.")
@click.option("--size", type=click.IntRange(64, 4096), default=512, show_default=True, help="Patch side (px).")
@click.option("--gsd", type=FiniteRange(0.03, 0.50), default=0.10, show_default=True,
              help="Metres per pixel (0.03 drone to 0.50 satellite; the detector works at 0.05-0.25).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder (images/, labels/, orientation.json).")
@click.option("--overwrite", is_flag=True, help="Write into a folder that already holds patches.")
@_synth_options
@click.pass_context
@command_errors
def synth_patches_command(ctx, osm_path, bbox, n, size, gsd, seed, out, overwrite, **kw) -> None:
    """Render rotated synthetic training patches (YOLO-seg labels, class 2 = zebra, 1 = bicycle crossing)."""
    from zebra_gis.synth import write_training_patches

    s = write_training_patches(osm_path, out, n=n, size=size, gsd=gsd, seed=seed, bbox=bbox,
                               options=_make_synth_options(kw), overwrite=overwrite, progress=ctx.obj["progress"])
    click.echo(f"{out}: {s['patches']} patches ({s['pedestrian_labels']} zebra, {s['bicycle_labels']} bicycle "
               f"labels) at {s['patches_per_s']} patches/s")


@main.command("detect-image")
@click.argument("image", type=click.Path(dir_okay=False))
@click.option("--gsd", type=FiniteRange(0.01, 5.0), default=None,
              help="Metres per pixel of IMAGE (required unless it is georeferenced in metres).")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="Output GeoJSON, replaced if it exists (default, or -: stdout).")
@click.option("--threshold", type=FiniteRange(0, 1), default=None, help="Detector score threshold (model default).")
@click.option("--cls-threshold", type=FiniteRange(0, 1), default=None,
              help="Classifier probability for verified=true (model default 0.5).")
@click.option("--detector", type=click.Path(dir_okay=False), default=None, help="Detector ONNX (default: shipped).")
@click.option("--classifier", type=click.Path(dir_okay=False), default=None, help="Classifier ONNX (default: shipped).")
@_threads_option
@click.option("--classify-border-cuts", is_flag=True,
              help="Let the classifier reject crossings cut by the image border too (by default they are kept "
                   "whatever it says: its crop there is mostly the mirrored border).")
@_tta_option
@click.pass_context
@command_errors
def detect_image_command(ctx, image, gsd, out, threshold, cls_threshold, detector, classifier, threads,
                         classify_border_cuts, tta) -> None:
    """Detect crossings in one plain image; GeoJSON FeatureCollection in pixel coordinates.

    \b
    One Polygon feature per crossing, its footprint: coordinates in pixels of IMAGE (x to the
    right, y down, origin at the top-left corner of the image), four corners, closed ring.
    Properties: score and classifier_score (0-1), verified (bool), stripe_angle_deg (each
    stripe's long axis: the traffic) and crossing_angle_deg (the walking direction, the stripes'
    perpendicular; the painted band's where a diagonal crossing's skew was measured), both in
    the image frame, degrees clockwise from image-up in [0, 180) (null when not measurable);
    skew_deg, band_measured, orientation_confidence, center_x, center_y, area_m2, cut_by_border.
    """
    import json as _json

    from zebra_gis.detect import detect_image, write_geojson
    from zebra_gis.export.atomic import check_output_path

    if out == "-":  # the usual "standard output" of command-line tools
        out = None
    if out is not None:
        check_output_path(out, overwrite=True, option="--out", suffixes=(".geojson", ".json"),
                          inputs=[("IMAGE", image), *_run_inputs(detector=detector, classifier=classifier)])
    fc = detect_image(image, gsd=gsd, score_threshold=threshold, cls_threshold=cls_threshold,
                      detector=detector, classifier=classifier, threads=threads, tta=tta,
                      classify_border_cuts=classify_border_cuts)
    if out is None:
        click.echo(_json.dumps(fc))
        return
    write_geojson(fc, out)
    n_ver = sum(f["properties"]["verified"] for f in fc["features"])
    click.echo(f"{out}: {len(fc['features'])} crossings ({n_ver} verified)", err=True)


def _num(v: Any, fmt: str = ".3f") -> str:
    """``v`` formatted, or ``n/a`` for None / NaN: a ratio that is 0 / 0 (precision without a
    detection, recall without a truth; see :func:`zebra_gis.evaluate.summarise`)."""
    return format(v, fmt) if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"


def _span(iv: Any, fmt: str = ".3f") -> str:
    """A ``[low, high]`` interval as ``low–high``, or ``n/a`` for None (every resample 0 / 0)."""
    return f"{_num(iv[0], fmt)}–{_num(iv[1], fmt)}" if iv else "n/a"


@main.command("evaluate")
@click.option("--images", type=click.Path(file_okay=False), default=None, help="Folder of images (with --labels).")
@click.option("--labels", type=click.Path(file_okay=False), default=None, help="Folder of YOLO-seg .txt labels.")
@click.option("--gsd", type=FiniteRange(0.01, 5.0), default=None,
              help="Metres per pixel of the images (YOLO mode; default: each image's own georeference, else 0.10).")
@click.option("--crossing-class", type=click.IntRange(0), default=2, show_default=True, help="YOLO class id of crossings.")
@click.option("--ortho", type=click.Path(dir_okay=False), default=None, help="Synthetic ortho GeoTIFF (with --truth).")
@click.option("--truth", type=click.Path(dir_okay=False), default=None, help="labels.gpkg with a crossings layer.")
@click.option("--detections", type=click.Path(dir_okay=False), default=None,
              help="A `zebra-gis detect` GeoPackage: write the Fig. 5-style verification report (precision and "
                   "recall of the classifier and location checks across thresholds) against --truth, or against "
                   "the OSM crossings it holds when --truth is not given (those a chip looked at).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Output folder: metrics.json, per_image.csv, pr_curve.png (or verification.csv/.png).")
@click.option("--detector", type=click.Path(dir_okay=False), default=None, help="Detector ONNX (default: shipped).")
@click.option("--classifier", type=click.Path(dir_okay=False), default=None, help="Classifier ONNX (default: shipped).")
@click.option("--no-classifier", is_flag=True, help="Score the detector alone.")
@click.option("--threshold", type=FiniteRange(0, 1), default=None, help="Detector score threshold.")
@click.option("--cls-threshold", type=_range_type(_ranges.CLS_THRESHOLD), default=None, help="Classifier threshold.")
@click.option("--min-visible", type=FiniteRange(0, 1), default=0.2, show_default=True,
              help="Synthetic truth showing less of its paint (in the image) is don't care; 0 scores all "
                   "(also with --detections).")
@click.option("--image-list", type=click.Path(dir_okay=False), default=None,
              help="Only these images: a text file (one path per line) or a split JSON written by "
                   "train-detector --split-cache (its 'val' list); still give --images and --labels: the "
                   "dataset's images/ and labels/ roots.")
@click.option("--review", type=click.Path(dir_okay=False), default=None,
              help="Label-review JSON (e.g. benchmarks/data/poznan_val_review.json): reviewed label errors "
                   "and unlabelled crossings become don't care.")
@click.option("--merge-tol", "merge_tol", type=FiniteRange(0, 10), default=None,
              help="YOLO mode: also merge crossing labels lying within this many metres of each other "
                   "(default 0: overlapping pieces only; 1 = the protocol of releases <= 1.3.1).")
@click.option("--classify-border-cuts", is_flag=True,
              help="Let the classifier reject crossings cut by the image border (the ortho's in scene mode) "
                   "too; by default they are kept whatever it says, as detect-image keeps them.")
@click.option("--match-distance", "match_distance", type=_range_type(_ranges.MATCH_DISTANCE_M), default=None,
              help="--detections without --truth: metres within which a detection's centre matches an OSM "
                   "crossing (hand-placed points) [default: 5, the conflation's radius]. Labelled footprints "
                   "match at IoU >= 0.3 or 1.5 m.")
@_tta_option
@_threads_option
@click.pass_context
@command_errors
def evaluate_command(ctx, images, labels, gsd, crossing_class, ortho, truth, detections, out_dir, detector,
                     classifier, no_classifier, threshold, cls_threshold, min_visible, image_list, review,
                     merge_tol, classify_border_cuts, match_distance, tta, threads) -> None:
    """Precision, recall, F1, AP@0.5, centroid and orientation errors of the detector; or (with
    --detections) the verification report of a detection run."""
    from zebra_gis.evaluate import evaluate_scene, evaluate_yolo_folder, write_report
    from zebra_gis.export.atomic import check_output_folder

    check_output_folder(out_dir, option="--out")  # before minutes of work, not after
    modes = [m for m, on in (("--detections", detections), ("--ortho", ortho), ("--images/--labels", images or labels))
             if on]
    if len(modes) > 1:
        raise click.UsageError(f"give one kind of input, not {' and '.join(modes)}: --images and --labels (YOLO-seg "
                               "folders), --ortho and --truth (a synthetic scene), or --detections [--truth]")
    if not (images or labels):
        yolo_only = [o for o, v in (("--image-list", image_list), ("--review", review), ("--merge-tol", merge_tol))
                     if v is not None]
        if yolo_only:
            said = " and ".join([", ".join(yolo_only[:-1]), yolo_only[-1]] if len(yolo_only) > 1 else yolo_only)
            raise click.UsageError(f"{said} {'apply' if len(yolo_only) > 1 else 'applies'} to --images/--labels "
                                   "folders only")
    if match_distance is not None and not (detections and not truth):
        raise click.UsageError("--match-distance applies to --detections without --truth (OSM crossings as the "
                               "truth); labelled footprints match at IoU >= 0.3 or centres within 1.5 m")
    if detections:
        from zebra_gis.verification_report import evaluate_verification

        r = evaluate_verification(detections, out_dir, truth=truth, min_visible=min_visible,
                                  match_distance_m=match_distance)
        sw = r["sweep"]
        base = sw[sw.method == "none"].iloc[0]
        both = sw[(sw.method == "both") & (sw.threshold.round(3) == 0.5)]
        tail = (f"; classifier 0.5 + location: P={_num(both.iloc[0].precision)} R={_num(both.iloc[0].recall)}"
                if len(both) else "")
        a = r["as_run"]

        def num(key: str, fmt: str = ".2f") -> str:
            return _num(a.get(key), fmt)

        run = (f"; as run (verified): P={num('precision', '.3f')} R={num('recall', '.3f')} F1={num('f1', '.3f')}, "
               f"centre error median {num('center_err_median_m')} m, bearing error median "
               f"{num('bearing_err_median_deg')} / p95 {num('bearing_err_p95_deg')} deg" if a else "")
        left = (f", {r['osm_not_imaged']} OSM crossings where no chip looked left out" if r.get("osm_not_imaged")
                else "")
        if r.get("osm_maybe"):
            left += f", {r['osm_maybe']} whose tags do not say whether they are zebras don't care"
        how = (f"centres within {r['match_distance_m']:g} m" if truth is None
               else f"IoU >= 0.3 or centres within {r['match_distance_m']:g} m")
        click.echo(f"{r['n_detections']} detections vs {r['n_truth']} truth ({r['truth']}{left}; {int(base.n_truth)} "
                   f"scored, min visible {r['min_visible']:g}, matched at {how}): unverified "
                   f"P={_num(base.precision)} R={_num(base.recall)}{tail}{run}; {r['csv']}, {r['png']}, {r['json']}")
        return
    cls = False if no_classifier else classifier
    if ortho or truth:
        if not (ortho and truth):
            raise click.UsageError("scene mode needs both --ortho and --truth")
        res = evaluate_scene(ortho, truth, detector=detector, classifier=cls, score_threshold=threshold,
                             cls_threshold=cls_threshold, min_visible=min_visible, threads=threads,
                             tta=tta, progress=ctx.obj["progress"], classify_border_cuts=classify_border_cuts)
    elif images and labels:
        from zebra_gis.evaluate import read_image_list

        res = evaluate_yolo_folder(images, labels, gsd=gsd, crossing_class=crossing_class, detector=detector,
                                   classifier=cls, score_threshold=threshold, cls_threshold=cls_threshold,
                                   min_visible=min_visible, threads=threads, tta=tta,
                                   image_list=read_image_list(image_list, images) if image_list else None,
                                   review=review, progress=ctx.obj["progress"],
                                   classify_border_cuts=classify_border_cuts,
                                   **({} if merge_tol is None else {"merge_tol_m": merge_tol}))
    else:
        raise click.UsageError("give --images and --labels, or --ortho and --truth")
    paths = write_report(res, out_dir)
    s = res["summary"]
    ce = s["centroid_error_m"]["median"]
    # (n/a: a ratio that is 0 / 0, e.g. precision when nothing was detected; see summarise)
    click.echo(f"{s['images']} images, {s['n_truth']} crossings: P={_num(s['precision'])} R={_num(s['recall'])} "
               f"F1={_num(s['f1'])} AP50={_num(s['ap50'])} centroid median="
               f"{'n/a' if ce is None else f'{ce:.2f} m'}; {paths['json']}")
    ci = s.get("confidence")
    if ci:
        click.echo(f"  {ci['level']:.0%} intervals (images resampled, {ci['resamples']} times): "
                   f"P {_span(ci['precision'])}, R {_span(ci['recall'])}, F1 {_span(ci['f1'])}")
    dc = s.get("distinct_crossings")
    if dc:
        lo, hi = dc["recall_interval"]
        click.echo(f"  {dc['labels']} labels of {dc['n']} distinct synthetic crossings: {dc['found_in_every_patch']} "
                   f"found in every patch showing them, {dc['missed_in_every_patch']} in none; R {lo:.3f}–{hi:.3f} "
                   "with the crossings resampled (the patches overlap: misses of one crossing are not independent)")
    g = s.get("granularity_tolerant")
    if g and (g["split_parts"] or g["merged_truths"]):
        click.echo(f"  split/merged crossings: {g['split_parts']} split parts, {g['merged_truths']} merged truths; "
                   f"granularity-tolerant P={_num(g['precision'])} R={_num(g['recall'])} F1={_num(g['f1'])}")
    if "errors_csv" in paths:
        nfp = sum(e["kind"] == "false_positive" for e in res["errors"])
        click.echo(f"  {nfp} false positives and {len(res['errors']) - nfp} misses listed in "
                   f"{paths.get('errors_gpkg', paths['errors_csv'])}")


@main.command("compare-evaluations")
@click.argument("eval_a", type=click.Path())
@click.argument("eval_b", type=click.Path())
@click.option("--resamples", type=click.IntRange(100, 100000), default=2000, show_default=True,
              help="Bootstrap resamples of the images.")
@click.option("--level", type=FiniteRange(0.5, 0.999), default=0.95, show_default=True,
              help="Coverage of the intervals.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the resampling.")
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON.")
@command_errors
def compare_evaluations_command(eval_a, eval_b, resamples, level, seed, as_json) -> None:
    """Is B better than A? Paired bootstrap of two `evaluate` runs on the same images.

    EVAL_A and EVAL_B are `zebra-gis evaluate --out` folders (or their per_image.csv). The images are
    resampled with the same draws for both, so the intervals are those of the difference B − A.
    Both must have scored the same imagery: the imagery fingerprints of their metrics.json (each
    image's size and SHA-256) must agree (a report of an earlier release: the recorded path).
    """
    import json as _json

    from zebra_gis.evaluate import check_same_images, paired_bootstrap, read_per_image_csv

    rows_a, rows_b = read_per_image_csv(eval_a), read_per_image_csv(eval_b)
    how = check_same_images(eval_a, eval_b)
    if how == "path":
        click.echo("note: a metrics.json of an earlier release records no imagery fingerprint (or, for a VRT ortho, "
                   "none of the tiles it reads), so the imagery was "
                   "compared by its path only (not by content); evaluate both again to compare by content",
                   err=True)
    res = paired_bootstrap(rows_a, rows_b, resamples=resamples,
                           level=level, seed=seed)
    if as_json:
        click.echo(_json.dumps(res, indent=1))
        return
    ca, cb = res["counts"]["a"], res["counts"]["b"]
    click.echo(f"{res['images']} images; A: {ca['tp']} TP / {ca['fp']} FP / {ca['fn']} FN, "
               f"B: {cb['tp']} TP / {cb['fp']} FP / {cb['fn']} FN")
    for k in ("precision", "recall", "f1"):
        r = res[k]
        if r["interval"] is None or r["difference"] is None:
            # 0 / 0 for A or B (e.g. precision where one detected nothing): no difference to speak of
            click.echo(f"  {k:9s} A {_num(r['a'], '.4f')}  B {_num(r['b'], '.4f')}  B−A n/a (undefined: "
                       f"{'no detection' if k == 'precision' else 'no truth' if k == 'recall' else 'neither'})")
            continue
        lo, hi = r["interval"]
        verdict = ("B higher" if lo > 0 else "B lower" if hi < 0 else "no clear difference")
        click.echo(f"  {k:9s} A {r['a']:.4f}  B {r['b']:.4f}  B−A {r['difference']:+.4f} "
                   f"[{lo:+.4f}, {hi:+.4f}] ({res['level']:.0%}); B higher in {r['share_b_better']:.0%} "
                   f"of resamples: {verdict}")


def _parse_width(width: str) -> tuple[int, int, int, int]:
    """``--width "16,32,48,64"`` → the four channel counts of the detector net."""
    try:
        widths = tuple(int(v) for v in width.split(","))
    except ValueError:
        widths = ()
    if len(widths) != 4:  # (their values are checked by the training function)
        raise click.BadParameter("--width needs four integers, e.g. 16,32,48,64")
    return widths


def _real_tile_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """Options of ``train-detector`` and ``train-classifier`` about the real tiles of --poznan."""
    func = click.option("--model-version", default=None,
                        help="Version written into the model's metadata (default the code's: give your own "
                             "model its own, detect records it).")(func)
    func = click.option("--keep-split", is_flag=True,
                        help="Validate on the folder's images/val and train on images/train (default: every "
                             "split pooled and split spatially, as Poznań's random split needs).")(func)
    func = click.option("--tile-gsd", type=FiniteRange(0.01, 5), default=0.10, show_default=True,
                        help="Metres per pixel of the --poznan tiles (resampled to the model's --gsd).")(func)
    func = click.option("--crossing-class", type=click.IntRange(0), default=2, show_default=True,
                        help="Label id of the crossings in the --poznan labels (the other ids are negatives).")(func)
    return func


@main.command("train-detector")
@click.option("--poznan", type=click.Path(file_okay=False), default=None,
              help="Real tiles in the poznan2023 layout (images/<split>/, labels/<split>/ YOLO-seg): Poznań or your own.")
@click.option("--synthetic", multiple=True, type=click.Path(file_okay=False), help="synth-patches folder (repeatable).")
@click.option("--synthetic-val", multiple=True, type=click.Path(file_okay=False),
              help="synth-patches folder of a held-out city, only evaluated (repeatable).")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output ONNX.")
@click.option("--epochs", type=click.IntRange(1), default=12, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--gsd", "model_gsd", type=FiniteRange(0.05, 0.5), default=None,
              help="Model GSD (m/px) [default: the --init ONNX's (or the ONNX beside a --init .pt), else 0.2].")
@click.option("--crop", type=click.IntRange(64, 1024), default=None,
              help="Training crop (px) [default: the --init ONNX's, else 128].")
@click.option("--width", default="16,32,48,64", show_default=True, help="Net channels at strides 2,4,8,16.")
@click.option("--batch-size", type=click.IntRange(1), default=16, show_default=True)
@click.option("--lr", type=FiniteRange(), default=3e-3, show_default=True)
@click.option("--split-seed", type=int, default=0, show_default=True,
              help="Seed of the spatial Poznań split (kept apart from --seed: same validation tiles).")
@click.option("--split-cache", type=click.Path(dir_okay=False), default=None, help="JSON cache of the spatial split.")
@click.option("--max-steps", type=click.IntRange(1), default=None, help="Stop after N steps (smoke test).")
@_threads_option
@click.option("--val-every", type=click.IntRange(1), default=3, show_default=True,
              help="Validate on the Poznań split every N epochs.")
@click.option("--tta", type=click.Choice(["1", "2", "4", "8"]), default=None,
              help="Test-time augmentation views stored as the model's inference default [default: the "
                   "--init ONNX's, else 1].")
@click.option("--init", type=click.Path(dir_okay=False), default=None,
              help="Warm start from a .pt state dict written by --save-state, or from a detector .onnx such "
                   "as the shipped one (fine-tuning; lower --lr); a narrower net is widened to --width "
                   "computing the same function.")
@click.option("--save-state", is_flag=True, help="Also write the weights as OUT with suffix .pt.")
@click.option("--poznan-repeat", type=click.IntRange(1, 10), default=1, show_default=True,
              help="Times each Poznań training tile is used per epoch (weight of the real imagery).")
@click.option("--threshold", "score_threshold", type=FiniteRange(0, 1, min_open=True, max_open=True),
              default=None,
              help="Operating score threshold stored in the metadata (and used for the validation figures) "
                   "[default: the --init ONNX's, else 0.7].")
@click.option("--separation-weight", type=FiniteRange(0, 100), default=0.0, show_default=True,
              help="U-Net-style extra loss weight on the background between nearby crossings (and cycle "
                   "crossings), so adjacent ones come out separate; 0 = off.")
@click.option("--separation-sigma", "separation_sigma_m", type=FiniteRange(0.1, 20), default=1.5,
              show_default=True, help="Its distance scale (metres).")
@click.option("--out-stride", type=click.Choice(["2", "4"]), default="4", show_default=True,
              help="Stride of the net's logits: 2 adds a decoder stage on the stem features (finer masks); "
                   "a stride-4 --init of the same width starts it at the same output.")
@click.option("--wear-p", type=FiniteRange(0, 1), default=0.0, show_default=True,
              help="Probability of wearing the paint of the crossings in a training crop (blotches blended "
                   "towards the asphalt); 0 = off.")
@click.option("--canopy-p", type=FiniteRange(0, 1), default=0.0, show_default=True,
              help="Probability of casting a tree canopy's shadow over the crossings in a training crop; 0 = off.")
@click.option("--hard-negatives-from", type=click.Path(dir_okay=False), multiple=True,
              help="Detector ONNX run once on the training images: where it finds a crossing that is not "
                   "labelled, the background loss is weighted up (its own false positives); repeat it for "
                   "the union of several detectors' false positives; default off.")
@click.option("--hard-negative-weight", type=FiniteRange(0, 100, min_open=True), default=3.0,
              show_default=True, help="Extra loss weight on those false positives (1 + this).")
@click.option("--hard-negative-score", type=FiniteRange(0, 1, min_open=True, max_open=True), default=0.3,
              show_default=True, help="Lowest detection score mined as a false positive.")
@click.option("--hard-negatives-on", type=click.Choice(["poznan", "synthetic", "all"]), default="poznan",
              show_default=True, help="Which training images are mined (renders hold worn crossings too faint "
                                      "to be labelled).")
@click.option("--log-file", type=click.Path(dir_okay=False), default=None, help="JSON-lines training log.")
@_real_tile_options
@click.pass_context
@command_errors
def train_detector_command(ctx, poznan, synthetic, synthetic_val, out, epochs, seed, model_gsd, crop, width,
                           batch_size, lr, split_seed, split_cache, max_steps, threads, val_every, tta, init, save_state,
                           poznan_repeat, score_threshold, separation_weight, separation_sigma_m,
                           out_stride, wear_p, canopy_p, hard_negatives_from, hard_negative_weight,
                           hard_negative_score, hard_negatives_on, log_file, crossing_class, tile_gsd, keep_split,
                           model_version) -> None:
    """Train the crossing detector (needs the [train] extra: torch, onnx) and export ONNX."""
    from zebra_gis.training.detector import train_detector

    widths = _parse_width(width)
    s = train_detector(out=out, poznan=poznan, synthetic=list(synthetic), synthetic_val=list(synthetic_val),
                       epochs=epochs, seed=seed, model_gsd=model_gsd, crop=crop, width=widths,
                       batch_size=batch_size, lr=lr,
                       split_seed=split_seed, split_cache=split_cache, max_steps=max_steps, threads=threads,
                       val_every=val_every,
                       tta=None if tta is None else int(tta), init=init, save_state=save_state,
                       poznan_repeat=poznan_repeat, crossing_class=crossing_class, tile_gsd=tile_gsd,
                       keep_split=keep_split, model_version=model_version,
                       score_threshold=score_threshold, separation_weight=separation_weight,
                       separation_sigma_m=separation_sigma_m, out_stride=int(out_stride), wear_p=wear_p,
                       canopy_p=canopy_p, hard_negatives_from=list(hard_negatives_from),
                       hard_negative_weight=hard_negative_weight, hard_negative_score=hard_negative_score,
                       hard_negatives_on=hard_negatives_on, log_file=log_file, progress=ctx.obj["progress"])
    click.echo(f"{out}: {s['params']} params, {s['steps']} steps in {s['train_s']:.0f} s; "
               f"val {json_summary(s['val_metrics'])}")


@main.command("average-detectors")
@click.argument("states", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--like", required=True, type=click.Path(dir_okay=False),
              help="ONNX detector whose metadata the average takes (one of the averaged runs).")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output ONNX.")
@click.option("--width", default="16,32,48,64", show_default=True, help="Net channels at strides 2,4,8,16.")
@click.option("--poznan", type=click.Path(file_okay=False), default=None,
              help="poznan2023 folder: validate the average on the spatial split (as train-detector).")
@click.option("--synthetic-val", multiple=True, type=click.Path(file_okay=False),
              help="synth-patches folder of a held-out city to validate on (repeatable).")
@click.option("--split-seed", type=int, default=0, show_default=True, help="Seed of the spatial Poznań split.")
@click.option("--split-cache", type=click.Path(dir_okay=False), default=None, help="JSON cache of the spatial split.")
@click.option("--save-state", is_flag=True, help="Also write the averaged weights as OUT with suffix .pt.")
@click.option("--threshold", "score_threshold", type=FiniteRange(0, 1, min_open=True, max_open=True),
              default=None, help="Operating score threshold for the metadata (default: that of --like).")
@command_errors
def average_detectors_command(states, like, out, width, poznan, synthetic_val, split_seed, split_cache,
                              save_state, score_threshold) -> None:
    """Average detectors fine-tuned from one --init (.pt files of --save-state, or detector .onnx files)
    into one ONNX."""
    from zebra_gis.training.detector import average_detectors

    if len(states) < 2:
        raise click.UsageError("give at least two detectors to average: .pt files of train-detector --save-state "
                               "or detector .onnx files")
    widths = _parse_width(width)
    s = average_detectors(list(states), out=out, like=like, width=widths, poznan=poznan,
                          synthetic_val=list(synthetic_val), split_seed=split_seed, split_cache=split_cache,
                          save_state=save_state, score_threshold=score_threshold)
    click.echo(f"{out}: mean of {len(states)} detectors, {s['size_mb']} MB; val {json_summary(s['val_metrics'])}")


@main.command("train-classifier")
@click.option("--poznan", type=click.Path(file_okay=False), default=None,
              help="Real tiles in the poznan2023 layout (images/<split>/, labels/<split>/ YOLO-seg): Poznań or your own.")
@click.option("--synthetic", multiple=True, type=click.Path(file_okay=False), help="synth-patches folder (repeatable).")
@click.option("--synthetic-val", multiple=True, type=click.Path(file_okay=False),
              help="synth-patches folder of a held-out city, only evaluated (repeatable).")
@click.option("--detector", type=click.Path(dir_okay=False), default=None,
              help="Detector ONNX whose false positives on the training images become hard negatives "
                   "(default: none mined; the shipped classifiers were mined with the shipped detector, "
                   "zebra_gis/models/detector.onnx).")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Output ONNX.")
@click.option("--epochs", type=click.IntRange(1), default=8, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--gsd", "model_gsd", type=FiniteRange(0.05, 0.5), default=None,
              help="Model GSD (m/px) of the crops (default: the --init's, else 0.2).")
@click.option("--crop-m", type=FiniteRange(4, 64), default=None,
              help="Crop side (metres; default: the --init's, else 16).")
@click.option("--lr", type=FiniteRange(0, min_open=True), default=3e-3, show_default=True,
              help="Peak learning rate (one-cycle); lower it (e.g. 1e-3) to fine-tune an --init.")
@click.option("--init", type=click.Path(dir_okay=False), default=None,
              help="Classifier ONNX to fine-tune instead of training from scratch (e.g. the shipped "
                   "zebra_gis/models/classifier.onnx on your own tiles); its GSD, crop and width are kept.")
@click.option("--split-seed", type=int, default=0, show_default=True,
              help="Seed of the spatial Poznań split (kept apart from --seed: same validation tiles).")
@click.option("--split-cache", type=click.Path(dir_okay=False), default=None, help="JSON cache of the spatial split.")
@click.option("--max-steps", type=click.IntRange(1), default=None, help="Stop after N steps (smoke test).")
@_threads_option
@click.option("--log-file", type=click.Path(dir_okay=False), default=None, help="JSON-lines training log.")
@click.option("--mine-at", type=click.Choice(["model", "source"]), default="model", show_default=True,
              help="Run --detector on the images after resampling to the classifier's --gsd, or at "
                   "their stored resolution (as on an orthophoto).")
@click.option("--hard-negative-weight", type=FiniteRange(0, min_open=True), default=1.0, show_default=True,
              help="Loss weight of the hard negatives (the detector's false positives, rendered hard negatives).")
@_real_tile_options
@click.pass_context
@command_errors
def train_classifier_command(ctx, poznan, synthetic, synthetic_val, detector, out, epochs, seed, model_gsd, crop_m,
                             lr, init, split_seed, split_cache, max_steps, threads, log_file, mine_at,
                             hard_negative_weight, crossing_class, tile_gsd, keep_split, model_version) -> None:
    """Train the verification classifier (needs the [train] extra) and export ONNX."""
    from zebra_gis.training.classifier import train_classifier

    s = train_classifier(out=out, poznan=poznan, synthetic=list(synthetic), synthetic_val=list(synthetic_val),
                         detector=detector, epochs=epochs, seed=seed, model_gsd=model_gsd, crop_size_m=crop_m,
                         lr=lr, init=init, split_seed=split_seed, split_cache=split_cache, max_steps=max_steps, threads=threads,
                         log_file=log_file, mine_at=mine_at, hard_negative_weight=hard_negative_weight,
                         crossing_class=crossing_class, tile_gsd=tile_gsd, keep_split=keep_split,
                         model_version=model_version, progress=ctx.obj["progress"])
    click.echo(f"{out}: {s['params']} params, {s['steps']} steps in {s['train_s']:.0f} s; "
               f"val {json_summary(s['val_metrics'])}")


def json_summary(d: dict) -> str:
    """Compact one-line JSON of a metrics dict (for training summaries)."""
    import json as _json

    return _json.dumps(d, separators=(",", ":"))[:400]


class Terminated(KeyboardInterrupt):
    """SIGTERM / SIGHUP turned into a KeyboardInterrupt (same clean-up); ``signum`` sets the exit status."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"signal {signum}")
        self.signum = signum


def _terminate(signum: int, _frame: Any) -> None:
    raise Terminated(signum)


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def run() -> None:
    """The ``zebra-gis`` console script: :func:`main`, with SIGTERM (``kill``, a job scheduler's
    time limit) and SIGHUP handled as Ctrl-C, so temporary files are removed and no output is
    half-written; the exit status is 128 + the signal's number (130 Ctrl-C, 143 SIGTERM, 129
    SIGHUP), 141 when the reader of stdout went away (``| head``)."""
    import signal

    for name in ("SIGTERM", "SIGHUP"):  # (SIGHUP: the terminal closed; not on Windows)
        sig = getattr(signal, name, None)
        # only where the default would kill the process: under nohup SIGHUP is ignored, and stays so
        if sig is not None and signal.getsignal(sig) is signal.SIG_DFL:
            signal.signal(sig, _terminate)
    try:
        main()
    except KeyboardInterrupt as exc:  # outside any command: as click starts, or exits after one
        sys.exit(128 + int(getattr(exc, "signum", 2)))  # quietly, as the signal's default would
    except SystemExit as exc:
        # --version / --help into a closed pipe: click exits 1 after wrapping stdout in its
        # PacifyFlushWrapper (by name: _PacifyFlushWrapper in click 8.5, the old name deprecated); 141 (128 +
        # SIGPIPE) as a command's output into a closed pipe
        if exc.code == 1 and type(sys.stdout).__name__.lstrip("_") == "PacifyFlushWrapper":
            sys.exit(141)
        raise


if __name__ == "__main__":  # python -m zebra_gis.cli
    run()
