"""ONNX export with zebra_gis metadata (``metadata_props`` = onnxruntime ``custom_metadata_map``)."""

from __future__ import annotations

import json
import logging
import os
import warnings
from pathlib import Path
from typing import Any

import torch

from zebra_gis.errors import OutputError

__all__ = ["export_onnx", "set_metadata"]

log = logging.getLogger(__name__)


def _value(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def set_metadata(path: str | os.PathLike, metadata: dict[str, Any]) -> None:
    """Replace the ``metadata_props`` of an ONNX file (values JSON-encoded unless strings)."""
    import onnx

    m = onnx.load(str(path))
    del m.metadata_props[:]
    for k, v in metadata.items():
        p = m.metadata_props.add()
        p.key = str(k)
        p.value = _value(v)
    m.producer_name = "zebra_gis"
    onnx.save(m, str(path))


def export_onnx(module: torch.nn.Module, example: torch.Tensor, out: str | os.PathLike,
                metadata: dict[str, Any], *, spatial_dynamic: bool = True, opset: int = 17) -> Path:
    """Export ``module`` (eval mode, CPU) to ``out`` atomically with ``metadata``.

    Input ``image`` is NCHW float32 RGB in 0–255; batch (and spatial, if ``spatial_dynamic``) axes
    are dynamic.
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
    out_axes = dict(axes) if spatial_dynamic else {0: "batch"}
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            torch.onnx.export(module, (example,), str(tmp), input_names=["image"], output_names=["output"],
                              dynamic_axes={"image": axes, "output": out_axes}, opset_version=opset,
                              dynamo=False)
        except TypeError:  # very old torch without the dynamo switch
            torch.onnx.export(module, (example,), str(tmp), input_names=["image"], output_names=["output"],
                              dynamic_axes={"image": axes, "output": out_axes}, opset_version=opset)
    onnx.checker.check_model(str(tmp))
    set_metadata(tmp, metadata)
    os.replace(tmp, out)
    log.info("exported %s (%.2f MB)", out, out.stat().st_size / 1e6)
    return out
