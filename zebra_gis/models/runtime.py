"""A small onnxruntime wrapper that reads the self-describing metadata of zebra_gis models.

Every shipped model carries ``metadata_props`` (onnxruntime's ``custom_metadata_map``) with at
least ``input_size``, ``gsd_m``, ``normalisation``, ``classes``, ``version``, ``architecture``,
``trained_at``, ``seed``, ``training_data`` and ``val_metrics``; values that are JSON are decoded.

The metadata (``task``, ``architecture``, ``classes``) and the graph's input and output shapes also
tell a crossing detector from a crossing classifier (:func:`model_kind`), so that one passed where
the other is expected is refused when it is loaded, not at inference with an onnxruntime error.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from zebra_gis.errors import (
    InputFileNotFoundError,
    ModelError,
    OptionError,
    check_number,
    exception_summary,
)

__all__ = ["OnnxModel", "import_onnxruntime", "package_model_path", "REQUIRED_METADATA", "MODEL_KINDS", "model_kind", "check_model_kind"]

log = logging.getLogger(__name__)

REQUIRED_METADATA = ("input_size", "gsd_m", "normalisation", "classes", "version", "architecture")
#: Ground sampling distances (m/px) a model may declare (training accepts the same range).
MODEL_GSD_RANGE_M = (0.01, 5.0)
#: Largest ``input_size`` side a model may declare (px).
MAX_INPUT_SIZE = 4096


def package_model_path(name: str) -> Path:
    """Path of a model shipped in ``zebra_gis/models`` (e.g. ``"detector.onnx"``).

    Parameters
    ----------
    name : str
        File name of the model inside the ``zebra_gis.models`` package.

    Returns
    -------
    pathlib.Path
        The model file's path (it exists).

    Raises
    ------
    ModelError
        The file is not in the installed package.
    """
    p = Path(str(resources.files("zebra_gis.models").joinpath(name)))
    if not p.exists():
        raise ModelError(f"shipped model {name} is missing from {p.parent}; reinstall zebra_gis or pass a model path")
    return p


#: the kinds of zebra_gis models and how messages name them
MODEL_KINDS = {"detector": "crossing detector", "classifier": "crossing classifier"}

# words of the metadata that name a kind: (key, {kind: words}); the first key that names exactly one
# kind decides, in this order (``task`` first; models without it are told by their other keys)
_KIND_WORDS: tuple[tuple[str, dict[str, tuple[str, ...]]], ...] = (
    ("task", {"detector": ("segmentation", "probability map"),
              "classifier": ("classif", "crop", "verification")}),
    ("architecture", {"detector": ("crossingsegnet", "segnet", "u-net", "unet"),
                      "classifier": ("cropclassifier", "classifier")}),
    ("classes", {"detector": ("background",), "classifier": ("not_crossing",)}),
)

# what to pass instead, for the kind a model is when the other kind was expected
_KIND_FIX = {
    "classifier": "pass it as --classifier, and a detector .onnx (e.g. the shipped detector.onnx) as --detector",
    "detector": "pass it as --detector, and a classifier .onnx (e.g. the shipped classifier.onnx) as --classifier",
}


def _short(value: Any, limit: int = 70) -> str:
    """``value`` for a one-line message: a string up to its first ``;``, at most ``limit`` characters."""
    text = value.split(";")[0].strip() if isinstance(value, str) else json.dumps(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def model_kind(metadata: dict[str, Any]) -> tuple[str | None, str]:
    """The kind of zebra_gis model that ``metadata`` describes, and the evidence.

    Parameters
    ----------
    metadata : dict
        Decoded ``custom_metadata_map`` (:attr:`OnnxModel.metadata`).

    Returns
    -------
    kind : str or None
        ``"detector"``, ``"classifier"``, or None when no key names one kind (a model of another
        origin; it is then judged by its graph alone, see :func:`check_model_kind`).
    evidence : str
        The key and value that decided, e.g. ``"task 'segmentation of ...'"``; empty with None.
    """
    for key, words in _KIND_WORDS:
        if key not in metadata or metadata[key] in (None, ""):
            continue
        value = metadata[key]
        text = (" ".join(map(str, value.values())) if isinstance(value, dict) else str(value)).lower()
        hits = [kind for kind, ws in words.items() if any(w in text for w in ws)]
        if len(hits) == 1:
            return hits[0], f"{key} {_short(value)!r}" if isinstance(value, str) else f"{key} {_short(value)}"
    return None, ""


def _static(dim: Any) -> int | None:
    return dim if isinstance(dim, int) and dim > 0 else None


def check_model_kind(model: OnnxModel, kind: str, *, fix: str | None = None) -> None:
    """Refuse a model that is not of ``kind`` (its metadata names the other kind, or its graph cannot
    run as one).

    Parameters
    ----------
    model : OnnxModel
        The loaded model.
    kind : {"detector", "classifier"}
        What the caller will run it as: a detector takes NCHW images of any height and width and
        gives ``(N, 1, H, W)`` probabilities; a classifier takes crops of its ``input_size`` and
        gives one probability per crop.
    fix : str, optional
        The fix named in the message (default: pass it as the other option of the CLI).

    Raises
    ------
    ModelError
        With a one-line message naming what the model is and what to pass instead.
    """
    if kind not in MODEL_KINDS:
        raise OptionError(f"kind must be one of {', '.join(MODEL_KINDS)}, got {kind!r}")
    name = model.path.name
    found, evidence = model_kind(model.metadata)
    if found is not None and found != kind:
        raise ModelError(f"{name} is a {MODEL_KINDS[found]} ({evidence}), not a {kind}; {fix or _KIND_FIX[found]}")
    fix = fix or f"give a {kind} .onnx written by zebra_gis.training (train-{kind})"
    inputs, outputs = model.session.get_inputs(), model.session.get_outputs()
    ishape = list(inputs[0].shape) if inputs else []
    oshape = list(outputs[0].shape) if outputs else []
    if len(ishape) != 4 or _static(ishape[1]) not in (None, 3):
        raise ModelError(f"{name} takes inputs of shape {ishape}, not NCHW RGB images (N, 3, H, W): it is not a "
                         f"zebra_gis {kind}; {fix}")
    side = [_static(d) for d in ishape[2:]]
    if kind == "detector":
        if any(d is not None for d in side):
            raise ModelError(f"{name} takes inputs of a fixed size {ishape[2]}x{ishape[3]} px (a crop classifier "
                             f"does), but a detector takes images of any size: it is not a detector; {fix}")
        if len(oshape) != 4 or _static(oshape[1]) not in (None, 1):
            raise ModelError(f"{name} gives outputs of shape {oshape}, not one probability map (N, 1, H, W): it is "
                             f"not a detector; {fix}")
    else:
        if len(oshape) not in (1, 2) or (len(oshape) == 2 and _static(oshape[1]) not in (None, 1)):
            raise ModelError(f"{name} gives outputs of shape {oshape}, not one probability per crop (N,): it is "
                             f"not a crossing classifier; {fix}")
        if all(d is not None for d in side) and "input_size" in model.metadata:
            size = model.input_size
            if side != [size, size]:
                raise ModelError(f"{name} takes {side[0]}x{side[1]} px crops but its metadata input_size is "
                                 f"{size}; re-export it with matching metadata")


def _decode(value: str) -> Any:
    try:
        return json.loads(value)
    except (json.JSONDecodeError, TypeError):
        return value


@contextlib.contextmanager
def _interrupts_held() -> Iterator[None]:
    """Hold Ctrl-C and the CLI's SIGTERM / SIGHUP until the block ends, then raise them.

    A KeyboardInterrupt raised while a C extension initialises (onnxruntime's pybind11 module
    runs Python code as it loads) comes out as ``ImportError: initialization failed`` with a
    traceback and exit 1, or aborts the process (``std::terminate``), instead of the one-line
    interrupt and exit 130 / 143 / 129: a signal arriving in that tenth of a second (a
    scheduler's ``kill`` at a random moment) did. Signals
    left to a handler that is not Python's (default, ignored) are not touched; outside the main
    thread (where handlers cannot be set) the block runs as it is.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    saved = {}
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None and callable(handler := signal.getsignal(sig)):
            saved[sig] = handler
            signal.signal(sig, lambda signum, _frame: held.append(signum))
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        if held:  # the first one, now, through its own handler
            signal.raise_signal(held[0])


def import_onnxruntime() -> Any:
    """``onnxruntime``, imported with its telemetry off unless the user chose otherwise.

    onnxruntime 1.29 and later upload usage events to Microsoft on Linux and macOS too, and keep
    a device identifier under ``~/.cache/Microsoft`` and a file in the temporary folder; the
    environment variable ``ORT_DISABLE_TELEMETRY=1``, read when onnxruntime is first imported,
    turns all of it off. zebra_gis needs no network at run time and writes only where it is told
    to, so it sets the variable unless it is set already (``ORT_DISABLE_TELEMETRY=0`` keeps
    onnxruntime's default). Where onnxruntime was imported before, the variable comes too late and
    :func:`onnxruntime.disable_telemetry_events` is all that can still be asked.

    Returns
    -------
    module
        The ``onnxruntime`` module.
    """
    os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
    with _interrupts_held():
        import onnxruntime as ort

    if os.environ.get("ORT_DISABLE_TELEMETRY", "1").strip() not in ("0", "false", "False", ""):
        ort.disable_telemetry_events()
    return ort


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
    kind : {"detector", "classifier"}, optional
        Refuse a model that is not of this kind (:func:`check_model_kind`), before the metadata
        check, so that a classifier given as the detector is named as such.
    kind_fix : str, optional
        The fix named when ``kind`` does not fit (default: pass it as the other CLI option).

    Raises
    ------
    InputFileNotFoundError
        If ``path`` does not exist.
    ModelError
        If it is a folder, not a loadable ONNX model, not of ``kind``, or lacks (or has unusable)
        metadata.
    """

    def __init__(self, path: str | os.PathLike, *, threads: int = 2,
                 required: tuple[str, ...] = REQUIRED_METADATA, kind: str | None = None,
                 kind_fix: str | None = None) -> None:
        ort = import_onnxruntime()

        if not isinstance(path, (str, os.PathLike)):
            raise OptionError(f"a model is given as the path of an .onnx file, not as a {type(path).__name__}; "
                              "pass the file's path (or a Detector / Classifier object where the API takes one)")
        if not str(path).strip():
            raise ModelError("the model path is empty; give an .onnx file, or no path for the shipped model")
        self.path = Path(path)
        if not self.path.exists():
            raise InputFileNotFoundError(f"model file not found: {self.path}; check the path or use the shipped model")
        if not self.path.is_file():
            raise ModelError(f"{self.path} is a folder, not an ONNX model file; give the "
                             ".onnx file itself, or no path for the shipped model")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(check_number("threads", threads, low=1, high=256, integer=True))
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
        self._check_metadata_values()  # first: the kind check reads input_size
        if kind is not None:
            check_model_kind(self, kind, fix=kind_fix)
        missing = [k for k in required if k not in self.metadata]
        if missing:
            raise ModelError(f"model {self.path.name} lacks metadata {', '.join(missing)}; "
                             "export it with zebra_gis.training (train-detector / train-classifier)")
        self.input_name = self.session.get_inputs()[0].name
        self.output_name = self.session.get_outputs()[0].name
        self.threads = int(threads)

    def _check_metadata_values(self) -> None:
        """A :class:`ModelError` for a ``gsd_m`` or ``input_size`` that inference cannot use."""
        md, name = self.metadata, self.path.name
        if "gsd_m" in md:
            try:
                gsd = float(md["gsd_m"])
            except (TypeError, ValueError):
                gsd = math.nan
            if not (math.isfinite(gsd) and MODEL_GSD_RANGE_M[0] <= gsd <= MODEL_GSD_RANGE_M[1]):
                # (1e-6 m made detect resample a chip to 13.8 PiB)
                raise ModelError(f"model {name} has metadata gsd_m={md['gsd_m']!r}, not a ground sampling distance "
                                 f"from {MODEL_GSD_RANGE_M[0]:g} to {MODEL_GSD_RANGE_M[1]:g} m per pixel; re-export it "
                                 "with zebra_gis.training")
        if "input_size" in md:
            v = md["input_size"]
            sides = v if isinstance(v, list) else [v]
            if not sides or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                    and 1 <= x <= MAX_INPUT_SIZE and x == int(x) for x in sides):
                raise ModelError(f"model {name} has metadata input_size={v!r}, not a pixel size from 1 to "
                                 f"{MAX_INPUT_SIZE} (or [height, width]); re-export it with zebra_gis.training")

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
