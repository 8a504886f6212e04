"""What untrusted input may cost: HTTP answers read within a size and a time bound, and images
whose header declares more pixels than they may be decoded to.

A tile server, an Overpass endpoint or an image file from a stranger can declare a body of
terabytes, send it one byte a second, or compress a 30,000² image into 150 kB; these functions let
the XYZ source, the Overpass download and ``detect-image`` refuse such input before it exhausts
memory or hangs (the security review of the thirty-second session).
"""

from __future__ import annotations

import http.client
import io
import threading
import time
import warnings
from typing import Any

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

    Parameters
    ----------
    data : bytes or path
        The encoded image (PNG, JPEG, WebP, TIFF, GIF, BMP...), or its file.

    Returns
    -------
    tuple of int or None
        ``(width, height)``; None when Pillow cannot read a header from it (then the decoder's own
        checks apply).
    """
    from PIL import Image

    source = io.BytesIO(data) if isinstance(data, bytes | bytearray | memoryview) else data
    with _PIL_LOCK:  # Pillow's own bomb check raises without the size: off while the header is read
        old = Image.MAX_IMAGE_PIXELS
        Image.MAX_IMAGE_PIXELS = None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with Image.open(source) as im:
                    return int(im.size[0]), int(im.size[1])
        except Exception:  # noqa: BLE001 - not a header Pillow knows: no claim
            return None
        finally:
            Image.MAX_IMAGE_PIXELS = old


_PIL_LOCK = threading.Lock()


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
