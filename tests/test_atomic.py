"""write_atomically: the file appears whole or not at all; the old file survives a failure."""

from __future__ import annotations

import pytest

from zebra_gis.errors import OutputError
from zebra_gis.export.atomic import write_atomically


def test_write_atomically(tmp_path):
    p = tmp_path / "a.json"
    assert write_atomically(p, lambda t: t.write_text("one")) == p and p.read_text() == "one"

    def half_then(exc):
        def write(t):
            t.write_text("half")
            raise exc
        return write

    # a listed failure (torch reports disk errors as RuntimeError) is an OutputError with the fix
    with pytest.raises(OutputError, match=r"cannot write .*a\.json: disk full; use another disk"):
        write_atomically(p, half_then(RuntimeError("disk full\ndetails")), fix="use another disk",
                         errors=(OSError, RuntimeError))
    # anything else propagates as it is; either way no temp file is left and the old file survives
    with pytest.raises(KeyboardInterrupt):
        write_atomically(p, half_then(KeyboardInterrupt()))
    assert p.read_text() == "one" and sorted(x.name for x in tmp_path.iterdir()) == ["a.json"]
    # the temp name keeps the suffix (writers that choose a format or compression by it)
    seen = []
    write_atomically(tmp_path / "b.osm.bz2", lambda t: (seen.append(t.name), t.write_bytes(b"x")))
    assert seen[0].endswith(".bz2") and seen[0].startswith(".")
