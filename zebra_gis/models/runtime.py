"""A small onnxruntime wrapper that reads the self-describing metadata of zebra_gis models.

Every shipped model carries ``metadata_props`` (onnxruntime's ``custom_metadata_map``) with at
least ``input_size``, ``gsd_m``, ``normalisation``, ``classes``, ``version``, ``architecture``,
``trained_at``, ``seed``, ``training_data`` and ``val_metrics``; values that are JSON are decoded.
"""

from __future__ import annotations

import json
import logging
import os
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from zebra_gis.errors import InputFileNotFoundError, ModelError, exception_summary

__all__ = ["OnnxModel", "package_model_path", "REQUIRED_METADATA"]

log = logging.getLogger(__name__)

REQUIRED_METADATA = ("input_size", "gsd_m", "normalisation", "classes", "version", "architecture")


def package_model_path(name: str) -> Path:
    """Path of a model shipped in ``zebra_gis/models`` (e.g. ``"detector.onnx"``)."""
    p = Path(str(resources.files("zebra_gis.models").joinpath(name)))
    if not p.exists():
        raise ModelError(f"shipped model {name} is missing from {p.parent}; reinstall zebra_gis or pass a model path")
    return p


def _decode(value: str) -> Any:
    try:
        return json.loads(value)
    except (json.JSONDecodeError, TypeError):
        return value


class OnnxModel:
    """An onnxruntime CPU session plus decoded metadata.

    Parameters
    ----------
    path : path
        ``.onnx`` file.
    threads : int
        Intra-op threads of the session.
    required : sequence of str
        Metadata keys that must be present (else :class:`ModelError`).
    """

    def __init__(self, path: str | os.PathLike, *, threads: int = 2,
                 required: tuple[str, ...] = REQUIRED_METADATA) -> None:
        import onnxruntime as ort

        if not str(path).strip():
            raise ModelError("the model path is empty; give an .onnx file, or no path for the shipped model")
        self.path = Path(path)
        if not self.path.exists():
            raise InputFileNotFoundError(f"model file not found: {self.path}; check the path or use the shipped model")
        if not self.path.is_file():
            raise ModelError(f"{self.path} is a folder, not an ONNX model file; give the "
                             ".onnx file itself, or no path for the shipped model")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(1, int(threads))
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        # No busy-waiting of idle pool threads: the detector and the classifier each hold a session,
        # and with spinning on, one session's idle threads keep the cores busy while the other runs
        # (on 2 cores a detector call interleaved with classifier calls took 169 ms instead of 107).
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts,
                                                providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise ModelError(f"cannot load ONNX model {self.path.name}: {exception_summary(exc)}; "
                             "the file is corrupt or not an ONNX model") from None
        raw = self.session.get_modelmeta().custom_metadata_map
        self.metadata: dict[str, Any] = {k: _decode(v) for k, v in raw.items()}
        missing = [k for k in required if k not in self.metadata]
        if missing:
            raise ModelError(f"model {self.path.name} lacks metadata {', '.join(missing)}; "
                             "export it with zebra_gis.training (train-detector / train-classifier)")
        self.input_name = self.session.get_inputs()[0].name
        self.output_name = self.session.get_outputs()[0].name
        self.threads = int(threads)

    @property
    def gsd(self) -> float:
        """Model ground sampling distance (m/px)."""
        return float(self.metadata["gsd_m"])

    @property
    def input_size(self) -> int:
        """Nominal (training) input side in pixels."""
        v = self.metadata["input_size"]
        return int(v[0] if isinstance(v, list) else v)

    def run(self, batch: np.ndarray) -> np.ndarray:
        """Run on a float32 NCHW batch (RGB, 0–255; normalisation is inside the graph)."""
        x = np.ascontiguousarray(batch, dtype=np.float32)
        return self.session.run([self.output_name], {self.input_name: x})[0]

    def __repr__(self) -> str:
        return (f"OnnxModel({self.path.name}, {self.metadata.get('architecture', '?')}, "
                f"gsd={self.gsd:g} m, version={self.metadata.get('version', '?')})")
