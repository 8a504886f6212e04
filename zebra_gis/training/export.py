"""ONNX export with zebra_gis metadata (``metadata_props`` = onnxruntime ``custom_metadata_map``)."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from zebra_gis.errors import OutputError, exception_summary

__all__ = ["export_onnx", "set_metadata", "single_channel_head", "software_versions"]

log = logging.getLogger(__name__)


def _finite(v: Any) -> Any:
    """``v`` with NaN and infinities as None (JSON has no NaN: strict parsers refuse it), numpy
    scalars as Python numbers."""
    import math

    import numpy as np

    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


def _value(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(_finite(v), allow_nan=False, default=float)


def set_metadata(path: str | os.PathLike, metadata: dict[str, Any]) -> None:
    """Replace the ``metadata_props`` of an ONNX file (values JSON-encoded unless strings).

    The file is rewritten atomically: a failure (a full disk) leaves the model as it was.

    Parameters
    ----------
    path : str or os.PathLike
        The ONNX model to update.
    metadata : dict
        The new ``metadata_props`` (the old ones are all dropped): keys as strings, string values
        as they are, others as JSON (NaN and infinities as ``null``, numpy scalars as numbers).

    Raises
    ------
    InputFileNotFoundError
        ``path`` does not exist.
    CorruptFileError
        ``path`` is not an ONNX model.
    OptionError
        A metadata value that cannot be written as JSON.
    OutputError
        The file cannot be rewritten.
    """
    import onnx
    from google.protobuf.message import DecodeError

    from zebra_gis.errors import CorruptFileError, InputFileNotFoundError, OptionError
    from zebra_gis.export.atomic import write_atomically

    p = Path(path)
    if not p.is_file():
        raise InputFileNotFoundError(f"{p} does not exist (or is not a file); give the .onnx model to update")
    try:
        m = onnx.load(str(p))
    except (DecodeError, ValueError) as exc:
        raise CorruptFileError(f"{p.name} is not an ONNX model ({exception_summary(exc)}); give the .onnx file "
                               "written by train-detector / train-classifier") from None
    try:
        _put_metadata(m, metadata)
    except (TypeError, ValueError) as exc:
        raise OptionError(f"metadata for {p.name}: {exception_summary(exc)}; give strings, numbers, lists or "
                          "dicts of them") from None
    write_atomically(p, lambda tmp: onnx.save(m, str(tmp)), fix="check the folder's permissions and free space",
                     errors=(OSError, RuntimeError))


def _put_metadata(model: Any, metadata: dict[str, Any]) -> None:
    """Replace the ``metadata_props`` of an ``onnx.ModelProto`` in place."""
    del model.metadata_props[:]
    for k, v in metadata.items():
        p = model.metadata_props.add()
        p.key = str(k)
        p.value = _value(v)
    model.producer_name = "zebra_gis"


def single_channel_head(model: Any) -> bool:
    """Make the detector's final upsampling and sigmoid run on one channel, not eight; in place.

    onnxruntime's CPU layout optimiser stores convolution outputs in blocks of 8 channels, and
    the graph's last bilinear upsampling (×``out_stride``) and sigmoid inherit that layout from the
    one-channel head convolution: they then compute 8 full-resolution channels of which 7 are
    padding (a fifth of the run time of a 416×416 batch). A ``Reshape`` to ``(N, 1, H, W)`` between
    the head and the upsampling ends the blocked layout there. The output is unchanged (the
    reshape keeps every value where it is).

    Parameters
    ----------
    model : onnx.ModelProto
        A graph whose one-channel output ``(N, 1, H, W)`` comes from ``Resize`` → ``Sigmoid``
        (after the head convolution at stride 4, or the sum of the two heads at stride 2).

    Returns
    -------
    bool
        True when the reshape was inserted; False when the graph does not end that way or already
        has it.
    """
    from onnx import helper, numpy_helper

    g = model.graph
    producer = {o: n for n in g.node for o in n.output}
    out = producer.get(g.output[0].name)
    if out is None or out.op_type != "Sigmoid":
        return False
    resize = producer.get(out.input[0])
    if resize is None or resize.op_type != "Resize":
        return False
    head = producer.get(resize.input[0])
    dims = g.output[0].type.tensor_type.shape.dim
    if head is None or head.op_type == "Reshape" or len(dims) != 4 or dims[1].dim_value != 1:
        return False  # already reshaped, or not a one-channel map (Resize keeps the channel count)
    shape_name = "zebra_gis_single_channel_shape"
    if shape_name not in {t.name for t in g.initializer}:
        g.initializer.append(numpy_helper.from_array(np.array([0, 1, 0, 0], np.int64), shape_name))
    flat = f"{head.output[0]}_nchw"
    node = helper.make_node("Reshape", [head.output[0], shape_name], [flat], name="/SingleChannelHead")
    resize.input[0] = flat
    g.node.insert(list(g.node).index(resize), node)
    return True


def software_versions() -> dict[str, str]:
    """Versions of the software a model is trained and exported with (recorded in its metadata as
    ``software``: a rerun that does not reproduce the weights can be told apart by them).

    Returns
    -------
    dict
        ``python``, ``zebra_gis``, ``torch``, ``numpy``, ``opencv``, ``onnx`` and ``onnxruntime``.
    """
    import platform

    import cv2
    import onnx

    import zebra_gis
    from zebra_gis.models.runtime import import_onnxruntime

    onnxruntime = import_onnxruntime()

    return {"python": platform.python_version(), "zebra_gis": zebra_gis.__version__, "torch": torch.__version__,
            "numpy": np.__version__, "opencv": cv2.__version__, "onnx": onnx.__version__,
            "onnxruntime": onnxruntime.__version__}


def export_onnx(module: torch.nn.Module, example: torch.Tensor, out: str | os.PathLike,
                metadata: dict[str, Any], *, spatial_dynamic: bool = True, opset: int = 17) -> Path:
    """Export ``module`` (eval mode, CPU) to ``out`` atomically with ``metadata``.

    Input ``image`` is NCHW float32 RGB in 0–255; batch (and spatial, if ``spatial_dynamic``) axes
    are dynamic.

    Parameters
    ----------
    module : torch.nn.Module
        The net with its export wrapper (normalisation and output activation inside the graph,
        e.g. :class:`~zebra_gis.training.nets.SegExportWrapper`); it is put in eval mode on the CPU.
    example : torch.Tensor
        An input batch to trace with, ``(N, 3, H, W)``.
    out : str or os.PathLike
        ONNX file to write (its folder is created); the graph's input is named ``image``, its
        output ``output``.
    metadata : dict
        Written as the model's ``metadata_props`` (values JSON-encoded unless strings), with
        ``software`` set to this export's :func:`software_versions`.
    spatial_dynamic : bool, keyword-only
        Make the height and width axes of the input and output dynamic (else only the batch axis).
    opset : int, keyword-only
        ONNX opset version.

    Returns
    -------
    Path
        ``out``. A one-channel ``Resize`` → ``Sigmoid`` head gets the reshape of
        :func:`single_channel_head`; the model is checked with ``onnx.checker`` before it
        replaces ``out``.

    Raises
    ------
    OutputError
        If the folder of ``out`` cannot be created.
    """
    import onnx

    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {out.parent}: {exc.strerror}; choose a writable folder") from None
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}.onnx")
    module = module.eval().cpu()
    axes = {0: "batch"}
    if spatial_dynamic:
        axes.update({2: "height", 3: "width"})
    out_axes = dict(axes)  # the output's axes follow the input's
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                torch.onnx.export(module, (example,), str(tmp), input_names=["image"], output_names=["output"],
                                  dynamic_axes={"image": axes, "output": out_axes}, opset_version=opset,
                                  dynamo=False)
            except TypeError:  # very old torch without the dynamo switch
                torch.onnx.export(module, (example,), str(tmp), input_names=["image"], output_names=["output"],
                                  dynamic_axes={"image": axes, "output": out_axes}, opset_version=opset)
        # one read and one write of the exported graph: the head reshape and the metadata together
        model = onnx.load(str(tmp))
        single_channel_head(model)
        _put_metadata(model, {**metadata, "software": software_versions()})  # this export's (an average's too)
        onnx.checker.check_model(model)
        onnx.save(model, str(tmp))
        os.replace(tmp, out)
    except OSError as exc:  # a full disk, a folder made read-only meanwhile: out is left as it was
        raise OutputError(f"cannot write {out}: {exc.strerror or exc}; check the folder's permissions and free "
                          "space") from None
    finally:
        if tmp.exists():  # an export or check that failed leaves no temporary file behind
            with contextlib.suppress(OSError):
                tmp.unlink()
    log.info("exported %s (%.2f MB)", out, out.stat().st_size / 1e6)
    return out
