"""What untrusted input may cost: HTTP answers read within a size and a time bound, and images
whose header declares more pixels than they may be decoded to.

A tile server, an Overpass endpoint or an image file from a stranger can declare a body of
terabytes, send it one byte a second, or compress a 30,000² image into 150 kB; these functions let
the XYZ source, the Overpass download and ``detect-image`` refuse such input before it exhausts
memory or hangs (the security review of the thirty-second session).
"""

from __future__ import annotations

import http.client
import threading
import time
from typing import Any, Literal

from zebra_gis.errors import ZebraGisError

__all__ = ["BodyTooLarge", "BodyTooSlow", "read_body", "declared_image_size", "image_too_large"]


class BodyTooLarge(ZebraGisError, OSError):
    """An HTTP answer larger than the bound it is read with (declared or as sent)."""


class BodyTooSlow(ZebraGisError, TimeoutError):
    """An HTTP answer still arriving at its deadline (a server dripping it slowly), or whose
    reading was stopped."""


_CHUNK = 1 << 16


def read_body(resp: Any, *, max_bytes: int, deadline_s: float, stop: threading.Event | None = None) -> bytes:
    """The body of an HTTP response, read in pieces within a size and a time bound.

    ``urllib``'s own timeout bounds each socket read, not the whole answer: a server sending a
    byte every second never times out, and ``read()`` allocates whatever ``Content-Length`` says.

    Parameters
    ----------
    resp : http.client.HTTPResponse
        The open response (``urllib.request.urlopen``'s).
    max_bytes : int
        Most bytes accepted; a larger ``Content-Length`` is refused before anything is read.
    deadline_s : float
        Most seconds the whole body may take (each read also has the socket timeout).
    stop : threading.Event, optional
        Set when the reader should give up at once (a source closed, Ctrl-C).

    Returns
    -------
    bytes
        The body.

    Raises
    ------
    BodyTooLarge
        The declared or received size exceeds ``max_bytes``.
    BodyTooSlow
        The body was not complete within ``deadline_s``, or ``stop`` was set.
    http.client.IncompleteRead
        The connection closed before the declared ``Content-Length`` arrived (as ``read()``).
    """
    # http.client's own framing: None for a chunked answer (whatever a Content-Length says), 0 for
    # HEAD and 204/304; the header itself only for a response object without one
    length = getattr(resp, "length", None)
    if isinstance(length, int):
        size: int | None = length
    else:
        declared = resp.headers.get("Content-Length") if getattr(resp, "headers", None) else None
        try:
            size = int(declared) if declared is not None else None
        except ValueError:
            size = None
    if size is not None and size > max_bytes:
        raise BodyTooLarge(f"the answer declares {size / 1e6:.1f} MB, more than the {max_bytes / 1e6:g} MB accepted")
    end = time.monotonic() + deadline_s
    read = getattr(resp, "read1", None) or resp.read
    parts: list[bytes] = []
    total = 0
    while True:
        if stop is not None and stop.is_set():
            raise BodyTooSlow("stopped while the answer was arriving")
        if time.monotonic() > end:
            raise BodyTooSlow(f"the answer was not complete after {deadline_s:g} s ({total} bytes received)")
        chunk = read(_CHUNK)
        if not chunk:
            if size is not None and total < size:  # the connection closed early, as read() says
                raise http.client.IncompleteRead(b"".join(parts), size - total)
            return b"".join(parts)
        total += len(chunk)
        if total > max_bytes:
            raise BodyTooLarge(f"the answer is more than the {max_bytes / 1e6:g} MB accepted")
        parts.append(chunk)


def declared_image_size(data: bytes | str | Any) -> tuple[int, int] | None:
    """Width and height an encoded image's header declares, read without decoding its pixels.

    PNG (``IHDR``), JPEG (the first ``SOFn`` frame header), GIF, BMP, WebP (``VP8``, ``VP8L``,
    ``VP8X``) and TIFF (the first IFD's width and length) are parsed here from the bytes: no
    decoder runs and no process-wide state is touched (a tile thread and the caller may read
    headers at once).

    Parameters
    ----------
    data : bytes or path
        The encoded image, or its file (its first 4 MB are read).

    Returns
    -------
    tuple of int or None
        ``(width, height)``; None for another format, or a header cut short.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        try:
            with open(data, "rb") as fh:
                data = fh.read(_HEADER_BYTES)
        except OSError:
            return None
    b = bytes(data[:_HEADER_BYTES])
    try:
        for parse in (_png_size, _jpeg_size, _gif_size, _bmp_size, _webp_size, _tiff_size):
            size = parse(b)
            if size is not None:
                return size
    except (IndexError, ValueError):  # a header cut short
        return None
    return None


_HEADER_BYTES = 4 * 1024 * 1024


def _u(b: bytes, at: int, n: int, order: Literal["big", "little"] = "big") -> int:
    if at + n > len(b):
        raise IndexError("header cut short")
    return int.from_bytes(b[at:at + n], order)


def _png_size(b: bytes) -> tuple[int, int] | None:
    if not b.startswith(b"\x89PNG\r\n\x1a\n") or b[12:16] != b"IHDR":
        return None
    return _u(b, 16, 4), _u(b, 20, 4)


#: JPEG frame markers (SOF0-SOF15 but DHT, JPG and DAC), whose header holds the image size.
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg_size(b: bytes) -> tuple[int, int] | None:
    if not b.startswith(b"\xff\xd8"):
        return None
    i = 2
    while i + 4 <= len(b):
        if b[i] != 0xFF:
            i += 1
            continue
        marker = b[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, 0xD8) or 0xD0 <= marker <= 0xD7:  # no length
            i += 2
            continue
        if marker in _SOF:
            return _u(b, i + 7, 2), _u(b, i + 5, 2)
        if marker == 0xDA:  # scan data before any frame header: none declared
            return None
        i += 2 + _u(b, i + 2, 2)
    raise IndexError("no frame header in the bytes read")


def _gif_size(b: bytes) -> tuple[int, int] | None:
    if not b.startswith((b"GIF87a", b"GIF89a")):
        return None
    return _u(b, 6, 2, "little"), _u(b, 8, 2, "little")


def _bmp_size(b: bytes) -> tuple[int, int] | None:
    if not b.startswith(b"BM"):
        return None
    if _u(b, 14, 4, "little") == 12:  # OS/2 BITMAPCOREHEADER
        return _u(b, 18, 2, "little"), _u(b, 20, 2, "little")
    w = int.from_bytes(b[18:22], "little", signed=True)
    h = int.from_bytes(b[22:26], "little", signed=True)
    if len(b) < 26:
        raise IndexError("header cut short")
    return abs(w), abs(h)


def _webp_size(b: bytes) -> tuple[int, int] | None:
    if not (b.startswith(b"RIFF") and b[8:12] == b"WEBP"):
        return None
    chunk = b[12:16]
    if chunk == b"VP8 ":
        return _u(b, 26, 2, "little") & 0x3FFF, _u(b, 28, 2, "little") & 0x3FFF
    if chunk == b"VP8L":
        bits = _u(b, 21, 4, "little")
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if chunk == b"VP8X":
        return _u(b, 24, 3, "little") + 1, _u(b, 27, 3, "little") + 1
    return None


def _tiff_size(b: bytes) -> tuple[int, int] | None:
    order: Literal["big", "little"]
    if b[:4] == b"II*\x00":
        order = "little"
    elif b[:4] == b"MM\x00*":
        order = "big"
    else:
        return None
    ifd = _u(b, 4, 4, order)
    found: dict[int, int] = {}
    for k in range(_u(b, ifd, 2, order)):
        at = ifd + 2 + 12 * k
        tag, kind = _u(b, at, 2, order), _u(b, at + 2, 2, order)
        if tag in (256, 257):  # ImageWidth, ImageLength: SHORT or LONG
            found[tag] = _u(b, at + 8, 2, order) if kind == 3 else _u(b, at + 8, 4, order)
    if 256 in found and 257 in found:
        return found[256], found[257]
    return None


def image_too_large(data: bytes | str | Any, *, max_pixels: int) -> str | None:
    """Why an encoded image may not be decoded (its header declares more than ``max_pixels``),
    or None.

    Parameters
    ----------
    data : bytes or path
        The encoded image, or its file.
    max_pixels : int
        Most pixels (width × height) it may decode to.

    Returns
    -------
    str or None
        ``"declares W×H px (N Mpx), more than M Mpx"``, or None when it declares no more (or no
        header could be read).
    """
    size = declared_image_size(data)
    if size is None or size[0] * size[1] <= max_pixels:
        return None
    w, h = size
    return f"declares {w}×{h} px ({w * h / 1e6:.0f} Mpx), more than {max_pixels / 1e6:g} Mpx"
