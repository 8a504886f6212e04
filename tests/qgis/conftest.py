"""Fixtures for tests that run inside QGIS's Python (Debian's /usr/bin/python3 + .venv-qgis).

Run them with::

    QT_QPA_PLATFORM=offscreen .venv-qgis/bin/python -m pytest tests/qgis

(``tests/test_qgis_plugin.py`` does exactly that from the main venv.) Under any Python without
QGIS these modules are not collected at all.
"""

import gc
import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PLUGIN_DIR = ROOT / "qgis_plugin"
SAMPLE_OSM = ROOT / "sample_data" / "paris_sample.osm.bz2"
SAMPLE_ORTHO = ROOT / "sample_data" / "paris_sample_ortho.tif"
QGIS_PYTHON_PLUGINS = "/usr/share/qgis/python/plugins"

try:  # QGIS's bindings: only in QGIS's Python
    import qgis.core  # noqa: F401
except ImportError:
    collect_ignore_glob = ["test_*.py"]


@pytest.fixture(scope="session")
def qgis_app():
    """One QgsApplication with Processing and the zebra_crossings provider, for the session."""
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    # A throw-away QGIS profile: never touch the user's settings.
    config = tempfile.mkdtemp(prefix="zebra_qgis_profile_")
    os.environ["QGIS_CUSTOM_CONFIG_PATH"] = config
    if QGIS_PYTHON_PLUGINS not in sys.path:
        sys.path.append(QGIS_PYTHON_PLUGINS)
    if str(PLUGIN_DIR) not in sys.path:
        sys.path.insert(0, str(PLUGIN_DIR))

    from qgis.core import QgsApplication

    app = QgsApplication([], False, config)
    app.initQgis()
    from processing.core.Processing import Processing

    Processing.initialize()
    import zebra_crossings

    plugin = zebra_crossings.classFactory(None)
    plugin.initProcessing()
    yield app
    from qgis.core import QgsProject

    QgsProject.instance().removeAllMapLayers()
    plugin.unload()
    gc.collect()
    app.exitQgis()


@pytest.fixture
def project(qgis_app):
    """The (cleared) QGIS project; layers are removed again after the test."""
    from qgis.core import QgsProject

    prj = QgsProject.instance()
    prj.removeAllMapLayers()
    yield prj
    prj.removeAllMapLayers()
    gc.collect()


@pytest.fixture(scope="session")
def sample_osm():
    assert SAMPLE_OSM.exists(), f"missing sample data {SAMPLE_OSM}"
    return str(SAMPLE_OSM)


@pytest.fixture(scope="session")
def sample_ortho():
    if not SAMPLE_ORTHO.exists():
        pytest.skip(f"sample orthophoto {SAMPLE_ORTHO.name} not made yet")
    return str(SAMPLE_ORTHO)


@pytest.fixture(scope="session")
def shipped_models():
    """The detector/classifier ONNX models the pipeline uses by default."""
    models = ROOT / "zebra_gis" / "models"
    missing = [n for n in ("detector.onnx", "classifier.onnx") if not (models / n).exists()]
    if missing:
        pytest.skip(
            f"shipped models not trained yet: {', '.join(missing)} missing in zebra_gis/models"
        )
    return models


class RecordingFeedback:
    """Factory for a QgsProcessingFeedback subclass recording progress and log lines."""

    @staticmethod
    def make(cancel_after_first_progress=False, cancel_on_message=None):
        """``cancel_after_first_progress``: Cancel pressed once the bar first moves;
        ``cancel_on_message``: once this message is written to the log."""
        from qgis.core import QgsProcessingFeedback

        class _Feedback(QgsProcessingFeedback):
            def __init__(self):
                super().__init__()
                self.progress = []
                self.infos = []
                self.errors = []
                self.warnings = []

            def setProgress(self, value):  # noqa: N802 - QGIS API
                self.progress.append(value)
                super().setProgress(value)
                if cancel_after_first_progress:
                    self.cancel()

            def pushInfo(self, info):  # noqa: N802 - QGIS API
                self.infos.append(info)
                super().pushInfo(info)
                if cancel_on_message is not None and info == cancel_on_message:
                    self.cancel()

            def pushWarning(self, warning):  # noqa: N802 - QGIS API
                self.warnings.append(warning)
                super().pushWarning(warning)

            def reportError(self, error, fatalError=False):  # noqa: N802,N803 - QGIS API
                self.errors.append(error)
                super().reportError(error, fatalError)

        return _Feedback()


@pytest.fixture
def feedback_factory():
    return RecordingFeedback.make


def pytest_configure(config):
    # rasterio 1.4 on Debian's affine warns about its own use of "*"; not ours to fix
    config.addinivalue_line("filterwarnings", "ignore:Use `@` matmul:PendingDeprecationWarning")
