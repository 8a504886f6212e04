"""The package type-checks: mypy, with the ``[tool.mypy]`` settings of pyproject.toml, finds no error."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_mypy_finds_no_error_in_the_package(tmp_path):
    pytest.importorskip("mypy")
    # the cache in tmp_path: the test writes nothing into the checkout (so it is a cold run: under a
    # minute on two cores; warm, with the cache kept, it would take a second)
    r = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "mypy_cache")],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"mypy exit status {r.returncode}:\n{r.stdout}{r.stderr}"
    assert "Success: no issues found" in r.stdout, r.stdout
