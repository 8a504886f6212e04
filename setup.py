"""Build hook (the project's metadata is in pyproject.toml): wheels carry the demo's inputs.

``sample_data/`` (the OpenStreetMap clip, its synthetic orthophoto and labels, ~8 MB) stays at the
top of the repository; a wheel gets a copy as ``zebra_gis/sample_data`` so that ``zebra-gis demo``
works after ``pip install``, outside a source checkout.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SAMPLE_FILES = ("paris_sample.osm.bz2", "paris_sample_ortho.tif",
                "paris_sample_labels.gpkg", "README.md")


class BuildPyWithSampleData(build_py):
    def run(self) -> None:
        # setuptools copies into build/lib but never deletes there: a module removed or renamed
        # since an earlier build in this checkout went on into every later wheel. Start clean,
        # unless the build goes into the sources themselves (build_py --build-lib . removed them all).
        here = Path(__file__).resolve().parent
        out = Path(self.build_lib).resolve() / "zebra_gis"
        if not getattr(self, "editable_mode", False) and out != here / "zebra_gis":
            shutil.rmtree(out, ignore_errors=True)
        super().run()
        src = here / "sample_data"
        if not (src / SAMPLE_FILES[0]).exists():  # e.g. a trimmed source tree: the demo then says so
            return
        dst = Path(self.build_lib) / "zebra_gis" / "sample_data"
        dst.mkdir(parents=True, exist_ok=True)
        for name in SAMPLE_FILES:
            shutil.copy2(src / name, dst / name)


setup(cmdclass={"build_py": BuildPyWithSampleData})
