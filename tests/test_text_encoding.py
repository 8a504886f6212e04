"""Text files zebra_gis writes or reads (CSV reports, image lists) are UTF-8 whatever the locale."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from zebra_gis.errors import CorruptFileError
from zebra_gis.evaluate import read_image_list

ROOT = Path(__file__).resolve().parents[1]
NAME = "Plac_Świętego_Marcina.jpg"


def test_report_csv_is_utf8_under_an_ascii_locale(tmp_path):
    """open() without an encoding wrote per_image.csv in the locale's: under a non-UTF-8 locale
    (LC_ALL=C without UTF-8 mode, a cp1252 Windows) a non-ASCII image name raised UnicodeEncodeError."""
    code = textwrap.dedent(f"""
        import locale
        from zebra_gis.evaluate import read_per_image_csv, write_report
        assert locale.getpreferredencoding(False).lower() not in ("utf-8", "utf8")
        res = {{"summary": {{"precision": 1.0, "recall": 1.0, "f1": 1.0, "tp": 1, "fp": 0, "fn": 0, "ap50": 1.0}},
               "pr": {{"threshold": [0.5], "precision": [1.0], "recall": [1.0]}},
               "per_image": [{{"image": {ascii(NAME)}, "tp": 1, "fp": 0, "fn": 0}}],
               "errors": [{{"image": {ascii(NAME)}, "kind": "fn", "x": 1.0, "y": 2.0}}]}}
        write_report(res, {str(tmp_path)!r})
        print(ascii(read_per_image_csv({str(tmp_path)!r})[0]["image"]))
    """)
    env = {**os.environ, "LC_ALL": "C", "LANG": "C", "PYTHONCOERCECLOCALE": "0", "PYTHONUTF8": "0",
           "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       encoding="utf-8", errors="replace", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == ascii(NAME)
    assert NAME.encode("utf-8") in (tmp_path / "per_image.csv").read_bytes()
    assert NAME.encode("utf-8") in (tmp_path / "errors.csv").read_bytes()


def test_image_list_with_a_utf8_bom(tmp_path, monkeypatch):
    """A BOM (Notepad's UTF-8) stayed on the first path: '1 listed image(s) not found, e.g. \\ufeffa.jpg'."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.jpg").write_bytes(b"")
    (tmp_path / NAME).write_bytes(b"")
    (tmp_path / "list.txt").write_bytes(b"\xef\xbb\xbfa.jpg\n" + NAME.encode("utf-8") + b"\n")
    assert [p.name for p in read_image_list(tmp_path / "list.txt")] == ["a.jpg", NAME]


def test_image_list_not_utf8_is_a_corrupt_file(tmp_path):
    """A Latin-2 list raised a bare UnicodeDecodeError (a traceback from zebra-gis evaluate)."""
    (tmp_path / "list.txt").write_bytes("Plac_Świętego.jpg\n".encode("iso8859-2"))
    with pytest.raises(CorruptFileError, match=r"list.txt is not UTF-8 text \(invalid .* at byte 5\); save the image list as UTF-8"):
        read_image_list(tmp_path / "list.txt")


def test_a_per_image_csv_saved_with_a_bom_is_read(tmp_path):
    """A per_image.csv opened and saved again in a spreadsheet ("CSV UTF-8") starts with a BOM:
    its first column was "\\ufeffimage", so the file had "no image / tp / fp / fn columns"."""
    from zebra_gis.evaluate import read_per_image_csv

    p = tmp_path / "per_image.csv"
    p.write_bytes("\ufeffimage,tp,fp,fn\nPoznań_1.png,2,1,0\n".encode())
    assert read_per_image_csv(p) == [{"image": "Poznań_1.png", "tp": "2", "fp": "1", "fn": "0"}]
