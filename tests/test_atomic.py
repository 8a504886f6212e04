"""write_atomically: the file appears whole or not at all; the old file survives a failure."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from zebra_gis.errors import OutputError, OutputExistsError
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


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_sigterm_stops_the_cli_like_ctrl_c(tmp_path, signame):
    """`kill` (SIGTERM, a scheduler's time limit) and SIGHUP (the terminal closed) are handled as
    Ctrl-C: the one-line message, exit 128 + the signal (143, 129: what schedulers read; it was 130
    for both, and SIGHUP killed the process leaving its temporary GeoPackage), no output and no
    temporary file left."""
    import signal
    import subprocess
    import sys
    import time

    sample = Path(__file__).parent.parent / "sample_data"
    out = tmp_path / "c.gpkg"
    proc = subprocess.Popen(
        [sys.executable, "-m", "zebra_gis.cli", "-q", "detect", "--osm", str(sample / "paris_sample.osm.bz2"),
         "--imagery", str(sample / "paris_sample_ortho.tif"), "--mode", "corridors", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # (a test run under nohup passes SIGHUP on ignored, and an ignored signal stays ignored)
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    time.sleep(8)  # in the chip loop (the whole run takes about a minute)
    assert proc.poll() is None
    sig = getattr(signal, signame)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert "Error: interrupted; no output file was replaced." in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def _cli_signalled(setup: str, args: list[str], *, gone: str, cwd=None):
    """Run the CLI in a child whose ``setup`` code defines ``when(*hook_args)``, installed as an
    audit hook (``setup`` starting ``# audit``) or a profile function: SIGTERM is raised, once, the
    first time it returns True, with ``[signalled]`` written to stderr first. Skips with ``gone``
    when it never does (a later library without that point)."""
    import subprocess
    import sys

    install = "sys.addaudithook(hook)" if setup.startswith("# audit") else "sys.setprofile(hook)"
    code = ("import signal, sys\n" + setup +
            "fired = []\n"
            "def hook(*a):\n"
            "    if not fired and when(*a):\n"
            "        fired.append(1)\n"
            "        sys.stderr.write('[signalled]\\n')\n"
            "        signal.raise_signal(signal.SIGTERM)\n"
            + install + "\n"
            "from zebra_gis.cli import run\n"
            "run()\n")
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300, cwd=cwd)
    if "[signalled]" not in r.stderr:
        pytest.skip(gone)
    return r


def test_sigterm_while_onnxruntime_initialises_is_a_clean_interrupt(tmp_path):
    """A signal landing while onnxruntime's C module initialises (it runs Python code as it loads)
    raised inside it: ``ImportError: initialization failed``, a traceback and exit 1 instead of
    143 (1 of 12 signal times in 0.05-7 s of a ``detect`` run; a loaded machine moves that tenth of
    a second to where test_sigterm_stops_the_cli_like_ctrl_c signals), or at the point used here,
    as pybind11 sets up its types, an abort (std::terminate, exit -6)."""
    import cv2
    import numpy as np

    img = tmp_path / "x.png"
    cv2.imwrite(str(img), np.full((96, 96, 3), 90, np.uint8))
    setup = ("# audit: as pybind11 sets up onnxruntime's types\n"
             "def when(event, args):\n"
             "    return event == 'object.__setattr__' and getattr(args[0], '__name__', '').startswith('pybind11_')\n")
    r = _cli_signalled(setup, ["-q", "detect-image", str(img), "--gsd", "0.1", "--out", str(tmp_path / "x.geojson")],
                       gone="onnxruntime's module set up no pybind11_ type: the point this test signals at is gone")
    assert r.returncode == 143, r.stderr[-3000:]
    assert r.stderr == "[signalled]\nError: interrupted; no output file was replaced.\n", r.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.png"]


def test_a_signal_outside_any_command_exits_quietly(tmp_path):
    """SIGTERM as click starts (before the command, outside its error handling) was a traceback
    ending in ``zebra_gis.cli.Terminated: signal 15`` and exit 1 (1 of 41 signal times in a
    training run): now the signal's exit status, 143, and nothing on stderr."""
    setup = ("def when(frame, event, arg):\n"
             "    return event == 'call' and frame.f_code.co_name == '_main_shell_completion'\n")
    r = _cli_signalled(setup, ["-q", "roads", "--help"], cwd=tmp_path,
                       gone="click calls no _main_shell_completion: the point this test signals at is gone")
    assert r.returncode == 143, r.stderr[-3000:]
    assert r.stderr == "[signalled]\n", r.stderr[-3000:]


def test_signals_ignored_by_the_caller_stay_ignored():
    """Under nohup (SIGHUP ignored) a run must survive the terminal closing: the CLI handles only
    the signals left at their default (it handled SIGHUP whatever, and a nohup run stopped)."""
    import subprocess
    import sys

    code = ("import signal, sys\n"
            "if sys.argv[1] == 'ignored':\n"
            "    signal.signal(signal.SIGHUP, signal.SIG_IGN)\n"
            "import zebra_gis.cli as cli\n"
            "cli.main = lambda: print(signal.getsignal(signal.SIGHUP) is signal.SIG_IGN,\n"
            "                         signal.getsignal(signal.SIGHUP) is cli._terminate)\n"
            "cli.run()\n")
    for how, said in (("ignored", "True False"), ("default", "False True")):
        r = subprocess.run([sys.executable, "-c", code, how], capture_output=True, text=True, timeout=120,
                           preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
        assert r.stdout.strip() == said, (how, r.stdout, r.stderr)


def test_a_reader_that_goes_away_ends_the_cli_quietly(tmp_path):
    """`zebra-gis detect-image x.png | head -c0` style: stdout closed before the GeoJSON is written.
    Exit 141 (128 + SIGPIPE, as cat and grep do) and nothing on stderr; it was exit 1 with "Error:
    Broken pipe; check the path, its folder's permissions and free disk space"."""
    import subprocess
    import sys

    import cv2
    import numpy as np

    img = tmp_path / "x.png"
    cv2.imwrite(str(img), np.full((96, 96, 3), 90, np.uint8))
    proc = subprocess.Popen([sys.executable, "-m", "zebra_gis", "-q", "detect-image", str(img), "--gsd", "0.1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader is gone before anything is written
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 141, err
    assert err == "", err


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


def test_file_names_that_are_not_utf8_are_named_before_any_work(tmp_path):
    """A Latin-1 name on a UTF-8 system (SMB/NFS mounts, old archives): named at once in one line.
    It was a 48-line UnicodeEncodeError traceback from rasterio, and as --osm the whole run went
    through before the GeoPackage write failed the same way."""
    import os
    import shutil
    import subprocess
    import sys

    sample = Path(__file__).parent.parent / "sample_data"
    latin = os.fsencode(tmp_path) + b"/lat\xe9n"
    os.makedirs(latin)
    shutil.copy(sample / "paris_sample_ortho.tif", latin + b"/ortho.tif")
    shutil.copy(sample / "paris_sample.osm.bz2", latin + b"/city.osm.bz2")
    (tmp_path / "tiles").mkdir()
    shutil.copy(sample / "paris_sample_ortho.tif", os.fsencode(tmp_path / "tiles") + b"/t\xe9.tif")
    osm, ortho = str(sample / "paris_sample.osm.bz2"), str(sample / "paris_sample_ortho.tif")
    cli = [sys.executable, "-m", "zebra_gis", "-q"]
    out = str(tmp_path / "o.gpkg")
    for args, said in (
            (["detect", "--osm", osm, "--imagery", latin + b"/ortho.tif", "--out", out],
             f"Error: --imagery {tmp_path}/lat\\xe9n/ortho.tif is not valid UTF-8; GDAL and SQLite need UTF-8"),
            (["detect", "--osm", latin + b"/city.osm.bz2", "--imagery", ortho, "--out", out], "Error: --osm "),
            (["detect-image", latin + b"/ortho.tif", "--gsd", "0.1"], "Error: IMAGE "),
            (["detect", "--osm", osm, "--imagery", str(tmp_path / "tiles"), "--out", out],
             "/tiles/t\\xe9.tif is not valid UTF-8; GDAL and SQLite need UTF-8 names")):
        r = subprocess.run([os.fsencode(a) for a in cli + args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 1 and said in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "o.gpkg").exists()


# --- cases found by mutation testing (round 3) ---


def test_dev_paths_are_written_into_even_when_they_lead_to_a_regular_file(tmp_path):
    """``--out /dev/stdout`` with stdout redirected to a file (``> result.geojson``) resolves to a
    regular file, but is still written into, not replaced by a temporary moved over /dev/stdout's
    target; any name under /dev or /proc is such an output, existing or not."""
    import os
    import subprocess
    import sys

    from zebra_gis.export.atomic import is_special_file

    assert is_special_file("/dev/zebra-gis-no-such-device") and is_special_file("/proc/self/fd/987654")
    assert not is_special_file(tmp_path / "x.geojson") and not is_special_file(tmp_path)
    if Path("/dev/shm").is_dir():  # a tmpfs folder: its files are ordinary outputs, written atomically
        from zebra_gis.export.atomic import check_output_path

        shm = Path("/dev/shm") / f"zebra-gis-test-{os.getpid()}.gpkg"
        assert not is_special_file(shm) and not shm.exists()
        assert check_output_path(shm, regular_file=True, suffixes=(".gpkg",), option="--out") == shm
    log = tmp_path / "log.txt"
    log.write_text("kept\n")
    code = ("import sys; from pathlib import Path; from zebra_gis.export.atomic import is_special_file, write_atomically; "
            "sys.stderr.write(str(is_special_file('/dev/stdout'))); "
            "write_atomically('/dev/stdout', lambda t: Path(t).open('a').write('new\\n'))")
    with log.open("a") as out:
        r = subprocess.run([sys.executable, "-c", code], stdout=out, stderr=subprocess.PIPE, text=True,
                           cwd=Path(__file__).resolve().parent.parent, timeout=120)
    assert r.returncode == 0 and r.stderr == "True", r.stderr
    assert log.read_text() == "kept\nnew\n"  # appended through the redirection, not replaced


def test_a_hard_link_of_an_input_is_that_input(tmp_path):
    """same_file sees two names of one file; an output that is a hard link of an input is refused."""
    import os

    from zebra_gis.export.atomic import check_output_path, same_file

    src = tmp_path / "city.osm"
    src.write_text("<osm/>")
    link = tmp_path / "link.osm"
    os.link(src, link)
    assert same_file(src, link) and same_file(link, src) and not same_file(src, tmp_path / "other.osm")
    with pytest.raises(OutputError, match=r"is the --osm input: writing it would destroy the input"):
        check_output_path(link, inputs=[("the --osm input", src)])


def test_write_together_is_all_or_nothing_and_a_ctrl_c_during_the_moves_finishes_them(tmp_path, monkeypatch):
    import os

    import zebra_gis.export.atomic as atomic

    def text(s):
        return lambda t: Path(t).write_text(s)

    def fail(t):
        Path(t).write_text("half")
        raise OSError(28, "No space left on device")

    names = [tmp_path / n for n in ("metrics.json", "per_image.csv", "pr_curve.png")]
    names[0].write_text("old")
    with pytest.raises(OutputError, match=r"cannot write .*per_image\.csv: No space left on device; choose a"):
        atomic.write_together([(names[0], text("new"), (OSError,)), (names[1], fail, (OSError,))], folder=tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"] and names[0].read_text() == "old"
    (tmp_path / "sub.csv").mkdir()
    with pytest.raises(OutputError, match=r"sub\.csv: it is a folder"):
        atomic.write_together([(names[0], text("new"), (OSError,)), (tmp_path / "sub.csv", text("x"), (OSError,))],
                              folder=tmp_path)
    assert names[0].read_text() == "old" and len(list(tmp_path.iterdir())) == 2
    real, calls = os.replace, []

    def replace_interrupted_once(a, b):
        calls.append(b)
        if len(calls) == 1:
            raise KeyboardInterrupt
        real(a, b)

    monkeypatch.setattr(atomic.os, "replace", replace_interrupted_once)
    with pytest.raises(KeyboardInterrupt) as err:
        atomic.write_together([(p, text(p.stem), (OSError,)) for p in names], folder=tmp_path)
    assert [p.read_text() for p in names] == ["metrics", "per_image", "pr_curve"]
    assert err.value.zebra_written == [str(tmp_path)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "per_image.csv", "pr_curve.png", "sub.csv"]


def test_a_failed_write_leaves_no_temporary_file(tmp_path):
    """A write that fails with a listed error (a full disk) removes its half-written temporary."""
    p = tmp_path / "a.json"
    p.write_text("one")

    def half(t):
        Path(t).write_text("half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match=r"cannot write .*a\.json: No space left on device; choose a writable path"):
        write_atomically(p, half)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.json"] and p.read_text() == "one"


def test_note_written_records_each_output_once():
    """An output moved into place by write_atomically and then reported again by write_both's
    handler is named once ("interrupted after a.gpkg and b.graphml", not "a.gpkg and a.gpkg and")."""
    from zebra_gis.export.atomic import note_written

    exc = KeyboardInterrupt()
    note_written(exc, Path("/o/a.gpkg"))
    note_written(exc, "/o/a.gpkg", "/o/b.graphml")
    assert exc.zebra_written == ["/o/a.gpkg", "/o/b.graphml"]


def test_write_both_writes_into_a_fifo_given_as_the_second_output(tmp_path):
    """A pipe as the second output (``--graphml`` into a FIFO) is written into after the first
    output, never replaced by a regular file moved over it."""
    import os
    import stat

    from zebra_gis.export.atomic import write_both

    fifo = tmp_path / "g.graphml"
    os.mkfifo(fifo)
    rd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # a reader, so that the writer does not block
    try:
        first = tmp_path / "a.gpkg"
        out = write_both(first, lambda: (first.write_text("gpkg"), 7)[1], fifo,
                         lambda t: Path(t).write_text("<graphml/>"))
        assert out == 7 and first.read_text() == "gpkg"
        assert stat.S_ISFIFO(os.stat(fifo).st_mode) and os.read(rd, 100) == b"<graphml/>"
    finally:
        os.close(rd)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gpkg", "g.graphml"]


# --- review of the hard-link move (dangling symlinks, the pair's message) ---


def test_a_dangling_symlink_output_is_replaced_without_overwrite(tmp_path):
    """check_output_path takes a dangling symlink for no file; the hard-link move found the name
    taken and said another program had created it (``--graphml`` / GeoTIFF outputs failed after
    the work, the GeoPackage already written): the link is replaced, as os.replace did."""
    from zebra_gis.export.atomic import check_output_path, move_into_place, write_both

    link = tmp_path / "g.graphml"
    link.symlink_to(tmp_path / "results" / "g.graphml")  # its folder does not exist
    assert check_output_path(link, overwrite=False, option="--graphml") == link
    first = tmp_path / "a.gpkg"
    assert write_both(first, lambda: (first.write_text("gpkg"), 3)[1], link, lambda t: Path(t).write_text("<g/>"),
                      what="the GraphML file", overwrite=False) == 3
    assert not link.is_symlink() and link.read_text() == "<g/>"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gpkg", "g.graphml"]
    tif = tmp_path / "o.tif"
    tif.symlink_to(tmp_path / "nowhere.tif")
    tmp = tmp_path / ".o.tmp.tif"
    tmp.write_bytes(b"II*\x00")
    move_into_place(tmp, tif, overwrite=False)
    assert not tif.is_symlink() and tif.read_bytes() == b"II*\x00" and not tmp.exists()
    tmp.write_bytes(b"new")
    with pytest.raises(OutputExistsError, match=r"o\.tif' was created by another program"):
        move_into_place(tmp, tif, overwrite=False)  # a real file there now: left as it is
    assert tif.read_bytes() == b"II*\x00"


def test_write_both_says_the_first_output_was_written_when_the_second_appeared(tmp_path):
    """Without overwrite, a second output another run created meanwhile is left as it is; the
    first is written by then, and the message says so (not "both or neither" silently broken)."""
    from zebra_gis.export.atomic import write_both

    first, second = tmp_path / "a.gpkg", tmp_path / "a.graphml"

    def write_first():
        first.write_text("mine")
        second.write_text("other run")

    with pytest.raises(OutputExistsError, match=r"^wrote .*a\.gpkg, but the GraphML file .*a\.graphml' was created "
                                                r"by another program"):
        write_both(first, write_first, second, lambda t: Path(t).write_text("mine"), what="the GraphML file",
                   overwrite=False)
    assert first.read_text() == "mine" and second.read_text() == "other run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gpkg", "a.graphml"]


def test_help_and_version_into_a_closed_pipe_exit_141_quietly():
    """`zebra-gis --help | true`: click's own handling of the broken pipe exited 1; now 141 as a
    command's output does (and nothing on stderr). Usage errors stay 2, --help into a pipe 0."""
    import subprocess
    import sys

    for args in (["--help"], ["--version"], ["detect", "--help"]):
        proc = subprocess.Popen([sys.executable, "-m", "zebra_gis", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        proc.stdout.close()
        err = proc.stderr.read()
        assert proc.wait(timeout=120) == 141, (args, err)
        assert err == "", err
    ok = subprocess.run([sys.executable, "-m", "zebra_gis", "--version"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0 and ok.stdout.startswith("zebra-gis, version")
    bad = subprocess.run([sys.executable, "-m", "zebra_gis", "detect", "--no-such-option"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and "No such option" in bad.stderr
