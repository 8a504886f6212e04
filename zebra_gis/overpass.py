"""OpenStreetMap data of an area from the Overpass API, as an OSM file the offline path reads.

``zebra-gis detect/roads --osm overpass --bbox W,S,E,N`` downloads, once, everything the road
model and the mapper export read from a file: the ``highway`` ways with all their nodes (ways
reaching out of the box are complete), crossing and signal nodes, and tram/light-rail tracks,
*with metadata* (``out meta``: versions and timestamps, which a JOSM review file must repeat).
Overpass leaves out every way that does not touch the box, also a street meeting a downloaded one
just outside it; the answer therefore also names the ``highway`` ways at the downloaded ways'
nodes, without their further nodes, as a clipped extract does: read with the bbox, they are the
edge of the data (:attr:`zebra_gis.osm.OsmData.cut`), so a junction near the box's edge is built
(its arms, ``at_data_edge``, the consolidation) as from an OSM file clipped to the same bbox.
The answer is kept in the Overpass cache (:func:`zebra_gis.osm.default_overpass_cache`) under a
name made from the query, so a rerun over the same bbox sends nothing; ``refresh=True`` asks
again. Only this module talks to Overpass for files; nothing here runs unless called.
"""

from __future__ import annotations

import hashlib
import http.client
import logging
import math
import os
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import cast

from zebra_gis.errors import EmptyAreaError, OptionError, ServiceError, exception_summary
from zebra_gis.limits import BodyTooLarge, read_body

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_ENDPOINT", "MAX_AREA_KM2", "overpass_query", "osm_file_from_overpass", "overpass_area"]

#: The public Overpass API's interpreter.
DEFAULT_ENDPOINT = "https://overpass-api.de/api/interpreter"
#: Largest bbox asked for at once (km²): the public servers refuse or time out on city-size areas;
#: download a regional extract (e.g. Geofabrik) for more.
MAX_AREA_KM2 = 25.0


def overpass_query(bbox: tuple[float, float, float, float], *, timeout_s: float = 180.0) -> str:
    """The Overpass QL query for ``bbox`` (W, S, E, N degrees): streets and paths with all their
    nodes, crossing and signal nodes, tram tracks; with metadata.

    Parameters
    ----------
    bbox : (W, S, E, N)
        Degrees (EPSG:4326), longitude first (the query's ``[bbox:S,W,N,E]`` is written from it).
    timeout_s : float, keyword-only
        The query's server-side ``[timeout:...]`` in seconds (rounded up to a whole second).

    Returns
    -------
    str
        The Overpass QL text (``[out:xml]``, ``out meta``): ``highway`` ways, tram / light-rail
        ways, ``highway=crossing|traffic_signals`` and ``crossing=*`` nodes, and every node of
        those ways; then the other ``highway`` ways at those nodes (ways that do not touch the
        box), without their nodes: the file marks where the box cut a street off, as the
        absent nodes of a clipped extract do.
    """
    w, s, e, n = bbox
    # the box on each query, not as a global [bbox:]: that one would also restrict way(bn), which
    # asks for the ways beyond the box
    box = f"({s:.7f},{w:.7f},{n:.7f},{e:.7f})"
    return (
        f"[out:xml][timeout:{int(math.ceil(timeout_s))}];\n"
        "(\n"
        f'  way["highway"]{box};\n'
        f'  way["railway"~"^(tram|light_rail)$"]{box};\n'
        f'  node["highway"~"^(crossing|traffic_signals)$"]{box};\n'
        f'  node["crossing"]{box};\n'
        ");\n"
        "(._;>;)->.streets;\n"
        ".streets out meta;\n"
        "(way(bn.streets)[\"highway\"]; - .streets;);\n"
        "out meta;\n"
    )


def overpass_area(
    bbox: tuple[float, float, float, float] | None = None,
    *,
    imagery: str | os.PathLike | None = None,
    margin_m: float = 0.0,
) -> tuple[float, float, float, float]:
    """The area whose OSM data to download: ``bbox``, or else the extent of a local ``imagery``
    raster, grown by ``margin_m`` metres on every side (the detection's OSM margin).

    Parameters
    ----------
    bbox : (W, S, E, N), optional
        Degrees; when given, ``imagery`` is not looked at.
    imagery : str or os.PathLike, optional, keyword-only
        A local georeferenced raster whose extent (in degrees) is the area when ``bbox`` is None;
        an XYZ URL template or tile folder is refused.
    margin_m : float, keyword-only
        Metres added on every side (:func:`zebra_gis.geo.bbox_buffered_m`); 0 or less adds nothing.

    Returns
    -------
    tuple of float
        ``(W, S, E, N)`` in degrees.

    Raises
    ------
    OptionError
        Neither a bbox nor a local raster (an XYZ service has no extent of its own).
    InputFileNotFoundError, ImageryError, NoGeoreferenceError, CRSError
        The raster cannot be read or located on the Earth.
    """
    from zebra_gis.geo import bbox_buffered_m

    if bbox is None:
        from zebra_gis.imagery import open_imagery
        from zebra_gis.imagery.xyz import is_tile_folder, is_xyz_template

        if imagery is None or is_xyz_template(os.fspath(imagery)) or is_tile_folder(imagery):
            why = " (tile imagery has no extent of its own)" if imagery is not None else ""
            raise OptionError("--osm overpass needs --bbox W,S,E,N: the area whose OSM data to download" + why)
        with open_imagery(imagery) as src:
            bbox = src.bounds_lonlat()
        log.info("Overpass area: the imagery's extent %s", ",".join(f"{v:.5f}" for v in bbox))
    return bbox_buffered_m(tuple(bbox), margin_m) if margin_m > 0 else cast("tuple[float, float, float, float]", tuple(bbox))


def _area_km2(bbox: tuple[float, float, float, float]) -> float:
    w, s, e, n = bbox
    lat = math.radians((s + n) / 2)
    return (e - w) * 111.32 * math.cos(lat) * (n - s) * 110.57


def osm_file_from_overpass(
    bbox: tuple[float, float, float, float],
    *,
    endpoint: str | None = None,
    timeout_s: float = 180.0,
    cache_dir: str | os.PathLike | None = None,
    refresh: bool = False,
    retries: int = 2,
    user_agent: str | None = None,
    margin_note: str = "",
) -> Path:
    """Download the OSM data of ``bbox`` from Overpass into a cached ``.osm`` file; its path.

    Parameters
    ----------
    bbox : (W, S, E, N)
        Degrees; at most :data:`MAX_AREA_KM2`.
    endpoint : str, keyword-only
        The interpreter URL (default :data:`DEFAULT_ENDPOINT`; a private instance for large jobs).
    timeout_s : float, keyword-only
        Server-side query timeout and the socket timeout (+30 s).
    cache_dir : path, keyword-only
        Where answers are kept (default :func:`zebra_gis.osm.default_overpass_cache`).
    refresh : bool, keyword-only
        Ask again even when the cache has the answer.
    retries : int, keyword-only
        Further tries after HTTP 429 / 5xx / a dropped connection (waiting 2, 4... s).
    user_agent : str, keyword-only
        Sent as ``User-Agent`` (default ``zebra_gis/<version>``).
    margin_note : str, keyword-only
        What grew the caller's bbox into ``bbox`` (e.g. "--osm-margin of 300 m"), for the message
        when the area is too large.

    Returns
    -------
    pathlib.Path
        The ``.osm`` file (OSM XML with versions), for :func:`zebra_gis.roads.road_model_from_file`.

    Raises
    ------
    OptionError
        A bbox larger than :data:`MAX_AREA_KM2`, or an invalid one.
    ServiceError
        Overpass unreachable, refusing (429/5xx after the retries), or answering with an error
        (a ``remark`` such as a runtime timeout or out-of-memory).
    EmptyAreaError
        The answer holds no street.
    """
    from zebra_gis import __version__
    from zebra_gis.export.atomic import write_atomically
    from zebra_gis.osm import default_overpass_cache

    w, s, e, n = (float(v) for v in bbox)
    if not (all(math.isfinite(v) for v in (w, s, e, n)) and w < e and s < n and -180 <= w and e <= 180
            and -90 <= s and n <= 90):
        raise OptionError(f"invalid bbox {tuple(bbox)}: need W < E and S < N in degrees (order W,S,E,N)")
    area = _area_km2((w, s, e, n))
    if area > MAX_AREA_KM2:
        grown = f" (with the {margin_note})" if margin_note else ""
        raise OptionError(f"the area to download{grown} covers {area:.1f} km², more than Overpass is asked for at "
                          f"once ({MAX_AREA_KM2:g} km²); choose a smaller bbox{' or margin' if margin_note else ''}, "
                          "or download an extract (e.g. from Geofabrik) and pass it as --osm")
    url = endpoint or DEFAULT_ENDPOINT
    try:
        parts = urllib.parse.urlsplit(url)
        host = parts.hostname
    except ValueError:  # "Invalid IPv6 URL" (an unclosed bracket): a traceback from urllib
        host = None
    if not host or parts.scheme not in ("http", "https"):
        raise OptionError(f"invalid Overpass endpoint {url!r}; give a URL like {DEFAULT_ENDPOINT}")
    query = overpass_query((w, s, e, n), timeout_s=timeout_s)
    key = hashlib.sha256(f"{url}\n{query}".encode()).hexdigest()[:16]
    folder = Path(cache_dir) if cache_dir is not None else default_overpass_cache()
    path = folder / f"osm_{w:.4f}_{s:.4f}_{e:.4f}_{n:.4f}_{key}.osm"
    if path.exists() and not refresh:
        log.info("OSM data of %s from the Overpass cache (%s, downloaded %s)", (w, s, e, n), path,
                 time.strftime("%Y-%m-%d %H:%M", time.localtime(path.stat().st_mtime)))
        return path
    data = _post(url, query, timeout_s=timeout_s + 30.0, retries=retries,
                 user_agent=user_agent or f"zebra_gis/{__version__} (crossing detection)")
    head = data[:2000].lstrip(b"\xef\xbb\xbf \t\r\n")
    if not head.startswith((b"<?xml", b"<osm")):
        raise ServiceError(f"{parts.hostname} answered with something other than OSM XML ({head[:80]!r}); "
                           "check the endpoint URL (an Overpass interpreter, e.g. .../api/interpreter)")
    if b"<!DOCTYPE" in data[:65536] or b"<!ENTITY" in data[:65536]:
        # Overpass never sends a DTD; one in an answer declares entities (XXE, entity expansion)
        raise ServiceError(f"the answer of {parts.hostname} declares a DTD, which Overpass never sends: refused, "
                           "nothing was kept; check --overpass-url (an Overpass interpreter you trust)")
    tail = data[-4000:]
    if b"<remark>" in data[:4000] or b"<remark>" in tail:
        remark = (tail if b"<remark>" in tail else data[:4000]).split(b"<remark>", 1)[1].split(b"</remark>", 1)[0]
        raise ServiceError(f"Overpass ({parts.hostname}) could not answer: {remark.decode('utf-8', 'replace').strip()}; "
                           "retry later, choose a smaller bbox, or use a local OSM file")
    if not data.rstrip().endswith(b"</osm>"):
        raise ServiceError(f"the answer of Overpass ({parts.hostname}) was cut off after {len(data)} bytes (no closing "
                           "</osm>); nothing was kept; retry, or use a local OSM file")
    if b'k="highway"' not in data and b"k='highway'" not in data:
        raise EmptyAreaError(f"Overpass has no streets in the bbox {w:g},{s:g},{e:g},{n:g}; check the bbox "
                             "(W,S,E,N in degrees, longitude first)")
    folder.mkdir(parents=True, exist_ok=True)
    write_atomically(path, lambda t: t.write_bytes(data), fix="check the Overpass cache folder is writable")
    log.info("OSM data of %s from %s: %.1f MB, kept in %s", (w, s, e, n), parts.hostname, len(data) / 1e6, path)
    return path


def _post(url: str, query: str, *, timeout_s: float, retries: int, user_agent: str) -> bytes:
    """POST the query; the answer's bytes. Retries 429 / 5xx / dropped connections."""
    body = urllib.parse.urlencode({"data": query}).encode()
    host = urllib.parse.urlsplit(url).hostname
    from zebra_gis.imagery.xyz import retry_after_s

    for attempt in range(retries + 1):
        req = urllib.request.Request(url, data=body, headers={"User-Agent": user_agent,
                                                              "Content-Type": "application/x-www-form-urlencoded"})
        wait = 2.0 * 2**attempt
        try:
            with urllib.request.urlopen(req, timeout=timeout_s) as resp:
                # bounded: an endpoint declaring gigabytes or dripping its answer is cut off
                return read_body(resp, max_bytes=MAX_ANSWER_BYTES, deadline_s=3.0 * timeout_s)
        except BodyTooLarge as exc:
            raise ServiceError(f"the answer of Overpass ({host}) is too large ({exc}); choose a smaller bbox or use a "
                               "local OSM extract (--osm FILE)") from None
        except urllib.error.HTTPError as exc:
            asked = retry_after_s(exc.headers.get("Retry-After") if exc.headers else None)
            exc.close()
            if exc.code == 400:
                raise ServiceError(f"Overpass ({host}) rejected the query as malformed (HTTP 400); is --overpass-url "
                                   "an Overpass interpreter (.../api/interpreter)?") from None
            if exc.code not in (429, 500, 502, 503, 504) or attempt == retries or (asked or 0) > _MAX_WAIT_S:
                why = "rate limit: too many requests" if exc.code == 429 else f"HTTP {exc.code}"
                raise ServiceError(f"Overpass ({host}) refused the query ({why}); retry later, use another endpoint "
                                   "(--overpass-url), or a local OSM file") from None
            wait = max(wait, asked or 0.0)
        except (urllib.error.URLError, TimeoutError, ConnectionError, OSError, http.client.HTTPException) as exc:
            if attempt == retries:
                reason = getattr(exc, "reason", exc)
                raise ServiceError(f"cannot reach Overpass at {host} or its answer broke off "
                                   f"({exception_summary(reason)}); check your connection or --overpass-url, retry, "
                                   "or use a local OSM file (--osm FILE)") from None
        time.sleep(wait)
    raise AssertionError("unreachable")


#: Largest Overpass answer read (bytes); a city centre's streets are tens of MB.
MAX_ANSWER_BYTES = 1024 * 1024 * 1024

#: Longest ``Retry-After`` waited for; a longer one is reported at once.
_MAX_WAIT_S = 60.0
