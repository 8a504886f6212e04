"""zebra_gis: zebra crossings and their orientations from orthophotos and OpenStreetMap."""

from __future__ import annotations

import logging

from zebra_gis.errors import (  # noqa: F401
    Cancelled,
    CorruptFileError,
    CRSError,
    EmptyAreaError,
    ImageryError,
    InputFileNotFoundError,
    ModelError,
    NoGeoreferenceError,
    OSMError,
    OutputError,
    OutputExistsError,
    ServiceError,
    UnsupportedFormatError,
    ZebraGisError,
)

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
