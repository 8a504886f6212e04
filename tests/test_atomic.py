"""write_atomically: the file appears whole or not at all; the old file survives a failure."""

from __future__ import annotations

from pathlib import Path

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


def test_exception_summary_is_one_line_even_for_blank_messages(tmp_path):
    from zebra_gis.errors import exception_summary

    assert exception_summary(RuntimeError("\n  first\nsecond")) == "first"
    assert exception_summary(RuntimeError("a\n\tb\nc"), lines=2) == "a b"
    assert exception_summary(ValueError("x" * 500), limit=50) == "x" * 49 + "…"
    # a long message ends at a word, never inside one
    msg = "It might help to specify the correct driver " * 10
    out = exception_summary(RuntimeError(msg), limit=60)
    assert len(out) <= 60 and out.endswith("…") and msg.startswith(out[:-1]) and out[-2] != " ", out
    assert out[:-1].split(" ")[-1] in msg.split(" "), out
    assert exception_summary(RuntimeError("")) == "RuntimeError"
    assert exception_summary(RuntimeError("  \n ")) == "RuntimeError"
    assert exception_summary(OSError(28, "No space left on device")) == "No space left on device"
    # a writer failing with a blank message still gives the one-line OutputError (it was an IndexError)
    with pytest.raises(OutputError, match=r"cannot write .*b\.txt: OSError; "):
        write_atomically(tmp_path / "b.txt", lambda t: (_ for _ in ()).throw(OSError(" ")))


def test_sigterm_stops_the_cli_like_ctrl_c(tmp_path):
    """`kill` (SIGTERM, a scheduler's time limit) is handled as Ctrl-C: the one-line message, exit
    130, no output and no temporary file left (without a handler the process just died)."""
    import signal
    import subprocess
    import sys
    import time

    sample = Path(__file__).parent.parent / "sample_data"
    out = tmp_path / "c.gpkg"
    proc = subprocess.Popen(
        [sys.executable, "-m", "zebra_gis.cli", "-q", "detect", "--osm", str(sample / "paris_sample.osm.bz2"),
         "--imagery", str(sample / "paris_sample_ortho.tif"), "--mode", "corridors", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(8)  # in the chip loop (the whole run takes about a minute)
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Error: interrupted; no output file was replaced." in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_the_sqlite_companions_of_a_temporary_named_like_a_pattern_go_too(tmp_path):
    """The companions were found with glob(tmp.name + "-*"): a name holding [ ] was a pattern."""
    from zebra_gis.export.atomic import remove_temporary

    tmp = tmp_path / ".out[1].gpkg.tmp"
    tmp.write_bytes(b"x")
    journal = tmp_path / ".out[1].gpkg.tmp-journal"
    journal.write_bytes(b"j")
    other = tmp_path / ".out1.gpkg.tmp-journal"  # what the pattern [1] matched instead
    other.write_bytes(b"o")
    remove_temporary(tmp)
    assert not tmp.exists() and not journal.exists() and other.exists()
