"""Network definitions (torch) of the crossing detector and the verification classifier.

Only imported by the training code (``torch`` is an optional dependency, extra ``[train]``).

* :class:`CrossingSegNet` — a light U-Net-like fully-convolutional net: stride-2 stem, plain 3×3
  convolutions down to stride 16 (with dilated convolutions for context), a decoder back to
  stride 4 with skip connections, and a 1-channel head giving crossing-mask logits at stride 4
  (optionally one more decoder stage refining them at stride 2, ``out_stride=2``).
  The exported ONNX graph appends a ×``out_stride`` bilinear upsampling and a sigmoid, so the model
  outputs a probability map at the input resolution.
* :class:`CropClassifier` — a small CNN with global average pooling giving one logit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812

from zebra_gis.errors import ModelError

__all__ = ["CrossingSegNet", "CropClassifier", "SegExportWrapper", "ClsExportWrapper", "calibrate_batchnorm",
           "calibrate_warm_start",
           "classifier_state_from_onnx", "count_params", "fold_batchnorm", "has_folded_batchnorm", "state_from_onnx",
           "stride_of_state", "width_of_state"]


def count_params(model: nn.Module) -> int:
    """Number of trainable parameters.

    Parameters
    ----------
    model : nn.Module
        Any torch module.

    Returns
    -------
    int
        Total number of elements of its parameters with ``requires_grad``.
    """
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


class ConvBNAct(nn.Sequential):
    def __init__(self, cin: int, cout: int, k: int = 3, stride: int = 1, groups: int = 1,
                 dilation: int = 1, act: bool = True) -> None:
        pad = dilation * (k - 1) // 2
        layers: list[nn.Module] = [
            nn.Conv2d(cin, cout, k, stride, pad, dilation=dilation, groups=groups, bias=False),
            nn.BatchNorm2d(cout),
        ]
        if act:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class CrossingSegNet(nn.Module):
    """Light U-Net-like segmentation net; crossing logits at stride 4 of the input.

    Plain 3×3 convolutions (they train several times faster than depthwise-separable ones on CPU),
    encoder to stride 16 with dilated convolutions for context (receptive field ≈ 40 m at 0.2 m/px),
    decoder back to stride 4 with skip connections. About 0.2 GMAC per 256×256 input.

    With ``out_stride=2`` a last decoder stage (the stride-4 features upsampled and joined with
    the stem's stride-2 features) adds a residual to the bilinearly upsampled stride-4 logits. Its
    last convolution starts at zero, so a net that loads stride-4 weights
    (:meth:`load_stride4`) starts from exactly the stride-4 net's logits, upsampled.

    Parameters
    ----------
    width : tuple of int
        Channels at strides 2, 4, 8, 16.
    out_stride : int
        Stride of the output logits: 4 (default) or 2.
    """

    def __init__(self, width: tuple[int, int, int, int] = (16, 32, 48, 64), out_stride: int = 4) -> None:
        super().__init__()
        if out_stride not in (2, 4):
            raise ModelError(f"out_stride must be 2 or 4, got {out_stride}")
        c1, c2, c3, c4 = width
        self.width = tuple(width)
        self.out_stride = int(out_stride)
        self.stem = ConvBNAct(3, c1, 3, 2)                                                      # /2
        self.enc2 = nn.Sequential(ConvBNAct(c1, c2, 3, 2), ConvBNAct(c2, c2))                   # /4
        self.enc3 = nn.Sequential(ConvBNAct(c2, c3, 3, 2), ConvBNAct(c3, c3, dilation=2))       # /8
        self.enc4 = nn.Sequential(ConvBNAct(c3, c4, 3, 2), ConvBNAct(c4, c4, dilation=2),
                                  ConvBNAct(c4, c4, dilation=4))                                # /16
        self.dec3 = nn.Sequential(ConvBNAct(c4 + c3, c3, 1), ConvBNAct(c3, c3))
        self.dec2 = nn.Sequential(ConvBNAct(c3 + c2, c2, 1), ConvBNAct(c2, c2))
        self.head = nn.Conv2d(c2, 1, 1)
        assert self.head.bias is not None  # (a Conv2d's bias=True, the default)
        nn.init.constant_(self.head.bias, -3.0)
        if self.out_stride == 2:
            self.dec1 = nn.Sequential(ConvBNAct(c2 + c1, c1, 1), ConvBNAct(c1, c1))
            self.head1 = nn.Conv2d(c1, 1, 1)
            nn.init.zeros_(self.head1.weight)
            assert self.head1.bias is not None  # (as head's)
            nn.init.zeros_(self.head1.bias)

    @staticmethod
    def _up(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)

    # per convolution: the width indices (0-3 = c1..c4, None = RGB / the 1-channel head) of its
    # input channel groups (decoder inputs are concatenations) and of its output channels
    _LAYERS: ClassVar[dict[str, tuple[list[int | None], int | None]]] = {
        "stem.0": ([None], 0), "enc2.0.0": ([0], 1), "enc2.1.0": ([1], 1), "enc3.0.0": ([1], 2),
        "enc3.1.0": ([2], 2), "enc4.0.0": ([2], 3), "enc4.1.0": ([3], 3), "enc4.2.0": ([3], 3),
        "dec3.0.0": ([3, 2], 2), "dec3.1.0": ([2], 2), "dec2.0.0": ([2, 1], 1), "dec2.1.0": ([1], 1),
        "head": ([1], None),
    }

    def load_widened(self, state: dict[str, torch.Tensor]) -> tuple[int, int, int, int]:
        """Load the weights of a *narrower* net so that this net computes exactly the same function.

        The old channels take the old weights; the extra channels keep their random initialisation
        but every weight from an extra channel into an old channel is zero, so the extra channels are
        silent until training makes use of them (function-preserving widening, as in Net2WiderNet).
        Batch-norm statistics of the old channels are copied too, so the eval-mode output is identical.

        Parameters
        ----------
        state : dict
            ``state_dict()`` of a :class:`CrossingSegNet` whose channels are all ≤ this net's.

        Returns
        -------
        tuple of int
            The width of the loaded net.

        Raises
        ------
        ModelError
            If the state is not a CrossingSegNet state, is wider than this net anywhere, or either
            net has ``out_stride`` 2.
        """
        old_w = width_of_state(state)
        if self.out_stride != 4 or stride_of_state(state) != 4:
            raise ModelError("only stride-4 nets can be widened; widen the stride-4 net first, then start the "
                             "stride-2 net from it (--out-stride 2 with --init of the same width)")
        if any(o > n for o, n in zip(old_w, self.width, strict=True)):
            raise ModelError(f"cannot widen a net of width {list(old_w)} to the narrower {list(self.width)}")
        new = {k: v.clone() for k, v in self.state_dict().items()}

        def index(groups: list[int | None], width: tuple[int, ...], base: tuple[int, ...]) -> list[int]:
            # positions, in a layout of ``width`` group sizes, of the channels that exist in ``base``
            out, start = [], 0
            for g in groups:
                n = 3 if g is None else width[g]
                o = 3 if g is None else base[g]
                out += list(range(start, start + o))
                start += n
            return out

        for name, (groups, out_g) in self._LAYERS.items():
            w_old = state[f"{name}.weight"]
            w_new = new[f"{name}.weight"]
            cols = index(groups, self.width, old_w)
            n_out_old = 1 if out_g is None else old_w[out_g]
            w_new[:n_out_old] = 0.0
            w_new[:n_out_old, cols] = w_old
            if name == "head":
                new["head.bias"] = state["head.bias"].clone()
                continue
            bn = name[:-1] + "1"  # ConvBNAct: index 0 = conv, 1 = batch norm
            for key in ("weight", "bias", "running_mean", "running_var"):
                new[f"{bn}.{key}"][:n_out_old] = state[f"{bn}.{key}"]
            new[f"{bn}.num_batches_tracked"] = state[f"{bn}.num_batches_tracked"].clone()
        self.load_state_dict(new)
        return old_w

    def load_stride4(self, state: dict[str, torch.Tensor]) -> None:
        """Load a stride-4 net's weights (same width) into this stride-2 net; the stride-2 stage
        keeps its initialisation (a zero last convolution), so the logits start as the stride-4
        net's, bilinearly upsampled ×2.

        Parameters
        ----------
        state : dict
            ``state_dict()`` of a stride-4 :class:`CrossingSegNet` of this net's width.

        Raises
        ------
        ModelError
            If this net is not a stride-2 net or ``state`` has other keys than a stride-4 net's.
        """
        if self.out_stride != 2:
            raise ModelError("load_stride4 needs a net with out_stride=2")
        own = self.state_dict()
        extra = {k for k in own if k.startswith(("dec1.", "head1."))}
        missing = set(own) - extra - set(state)
        unexpected = set(state) - set(own)
        if missing or unexpected:
            raise ModelError(f"not a stride-4 CrossingSegNet state of width {list(self.width)} "
                             f"(missing {sorted(missing)[:3]}, unexpected {sorted(unexpected)[:3]})")
        self.load_state_dict({**own, **state})

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s1 = self.stem(x)
        s2 = self.enc2(s1)
        s3 = self.enc3(s2)
        s4 = self.enc4(s3)
        d3 = self.dec3(torch.cat([self._up(s4, s3), s3], 1))
        d2 = self.dec2(torch.cat([self._up(d3, s2), s2], 1))
        if self.out_stride == 4:
            return self.head(d2)
        u = self._up(d2, s1)
        return self.head(u) + self.head1(self.dec1(torch.cat([u, s1], 1)))


def width_of_state(state: dict[str, torch.Tensor]) -> tuple[int, int, int, int]:
    """Channels at strides 2, 4, 8, 16 of the :class:`CrossingSegNet` that wrote ``state``.

    Parameters
    ----------
    state : dict
        A ``state_dict()`` (``.pt`` of ``save_state``, or read from an ONNX file by
        :func:`state_from_onnx`).

    Returns
    -------
    tuple of int
        The output channels of ``stem``, ``enc2``, ``enc3`` and ``enc4``.

    Raises
    ------
    ModelError
        If ``state`` is not a CrossingSegNet state dict.
    """
    try:
        return cast("tuple[int, int, int, int]", tuple(int(state[k].shape[0]) for k in (
            "stem.0.weight", "enc2.0.0.weight", "enc3.0.0.weight", "enc4.0.0.weight")))
    except (KeyError, AttributeError, IndexError, TypeError):
        raise ModelError("not the state dict of a CrossingSegNet (no stem/enc2/enc3/enc4 weights)") from None


def stride_of_state(state: dict[str, torch.Tensor]) -> int:
    """Output stride of the :class:`CrossingSegNet` that wrote ``state``.

    Parameters
    ----------
    state : dict
        A ``state_dict()``.

    Returns
    -------
    int
        2 when it holds the stride-2 stage (``head1``), else 4.
    """
    return 2 if "head1.weight" in state else 4


def _conv_bn_pairs(net: nn.Module) -> list[tuple[nn.Conv2d, nn.BatchNorm2d]]:
    # (a ConvBNAct is Conv2d, BatchNorm2d[, ReLU]; indexing an nn.Sequential is typed as any Module)
    return [(cast(nn.Conv2d, m[0]), cast(nn.BatchNorm2d, m[1])) for m in net.modules() if isinstance(m, ConvBNAct)]


def _bn_stats(bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    """``running_mean, running_var`` of a batch norm that tracks them (every one of these nets: its
    default ``track_running_stats=True``)."""
    mean, var = bn.running_mean, bn.running_var
    assert mean is not None and var is not None
    return mean, var


@torch.no_grad()
def fold_batchnorm(net: nn.Module) -> None:
    """Fold every batch norm's eval-mode affine map into the convolution before it, in place.

    Afterwards each batch norm is the identity in eval mode (weight 1, running mean 0, running
    variance ``1 - eps``) and its bias holds the folded shift, so the eval-mode function of ``net``
    is unchanged. This is the form in which the ONNX export stores the net (the exporter folds
    batch norms), and the form in which weights read back from an ONNX file
    (:func:`state_from_onnx`) and those of a ``.pt`` can be compared or averaged.

    Parameters
    ----------
    net : nn.Module
        A net built of ``ConvBNAct`` blocks (:class:`CrossingSegNet`, :class:`CropClassifier`).
    """
    for conv, bn in _conv_bn_pairs(net):
        mean, var = _bn_stats(bn)
        a = bn.weight / torch.sqrt(var + bn.eps)
        c = bn.bias - mean * a
        conv.weight.mul_(a.view(-1, 1, 1, 1))
        bn.weight.fill_(1.0)
        bn.bias.copy_(c)
        mean.zero_()
        var.fill_(1.0 - bn.eps)


def has_folded_batchnorm(net: nn.Module) -> bool:
    """True when every batch norm of ``net`` is the identity that :func:`fold_batchnorm` leaves
    (weight 1, running mean 0, running variance ``1 - eps``): the net holds folded weights.

    Parameters
    ----------
    net : nn.Module
        A net built of ``ConvBNAct`` blocks (:class:`CrossingSegNet`, :class:`CropClassifier`).

    Returns
    -------
    bool
        True when every batch norm is such an identity; False when any is not, or ``net`` has none.
    """
    pairs = _conv_bn_pairs(net)
    return bool(pairs) and all(
        bool((_bn_stats(bn)[0] == 0).all() and (bn.weight == 1).all()
             and torch.allclose(_bn_stats(bn)[1], torch.full_like(_bn_stats(bn)[1], 1.0 - bn.eps)))
        for _, bn in pairs)


@torch.no_grad()
def calibrate_batchnorm(net: nn.Module, batches: list[torch.Tensor]) -> dict[str, float]:
    """Set every batch norm's running statistics to those of its input on ``batches``, keeping the
    eval-mode function of ``net`` exactly as it is.

    Each batch norm computes ``a·z + c`` in eval mode. Its running mean and variance become the
    per-channel mean ``m`` and variance ``v`` of its input ``z`` over ``batches`` (one eval-mode
    pass, so the inputs are those of the unchanged net), and its weight and bias become
    ``a·sqrt(v + eps)`` and ``c + a·m``: the same eval-mode map. In training mode, which normalises
    by each batch's own statistics, the net then starts close to that function. This is what a
    warm start from folded weights (:func:`state_from_onnx`, whose batch norms are identities)
    needs before fine-tuning; without it the first training-mode steps see rescaled activations.

    Parameters
    ----------
    net : nn.Module
        A net built of ``ConvBNAct`` blocks.
    batches : list of torch.Tensor
        Normalised NCHW input batches representative of the training data.

    Returns
    -------
    dict
        ``layers`` (batch norms calibrated) and ``max_rel_change`` (the largest relative change
        of a running standard deviation: how far the old statistics were from the data's).
    """
    pairs = _conv_bn_pairs(net)
    if not batches:
        raise ModelError("calibrate_batchnorm needs at least one batch")
    sums: dict[int, list[torch.Tensor]] = {}

    def hook(idx: int):
        def fn(_module, inputs, _output):
            z = inputs[0].double()
            s = sums.setdefault(idx, [torch.zeros(z.shape[1], dtype=torch.float64),
                                      torch.zeros(z.shape[1], dtype=torch.float64), 0])
            s[0] += z.sum(dim=(0, 2, 3))
            s[1] += (z * z).sum(dim=(0, 2, 3))
            s[2] += z.shape[0] * z.shape[2] * z.shape[3]
        return fn

    was_training = net.training
    net.eval()
    handles = [bn.register_forward_hook(hook(i)) for i, (_, bn) in enumerate(pairs)]
    try:
        for x in batches:
            net(x)
    finally:
        for h in handles:
            h.remove()
    worst = 0.0
    for i, (_, bn) in enumerate(pairs):
        total, sq, n = sums[i]
        m = total / n
        v = (sq / n - m * m).clamp_min(0.0)
        mean, var = _bn_stats(bn)
        a = bn.weight.double() / torch.sqrt(var.double() + bn.eps)
        c = bn.bias.double() - mean.double() * a
        old_sd = torch.sqrt(var.double() + bn.eps)
        new_sd = torch.sqrt(v + bn.eps)
        worst = max(worst, float(((new_sd - old_sd).abs() / old_sd).max()))
        mean.copy_(m.float())
        var.copy_(v.float())
        bn.weight.copy_((a * new_sd).float())
        bn.bias.copy_((c + a * m).float())
    net.train(was_training)
    return {"layers": len(pairs), "max_rel_change": round(worst, 4)}


#: Random stream (beside a run's seed) of the batch-norm calibration crops of a warm start.
CALIBRATION_STREAM = 7919
#: Batches of training crops a warm start's batch norms are calibrated on.
CALIBRATION_BATCHES = 8


def calibrate_warm_start(net: nn.Module, batch: Any, *, n_samples: int, batch_size: int,
                         seed: int) -> dict[str, Any]:
    """:func:`calibrate_batchnorm` on :data:`CALIBRATION_BATCHES` batches of training crops: what
    a warm start from folded weights (an ONNX file) needs before fine-tuning.

    Parameters
    ----------
    net : nn.Module
        The net, its folded weights loaded.
    batch : callable
        ``batch(rng, indices) -> torch.Tensor``: the normalised NCHW batch of the training
        samples (or candidates) ``indices``, augmented with ``rng``.
    n_samples : int
        Number of training samples to draw from.
    batch_size : int
        Samples per batch (at most ``n_samples``).
    seed : int
        The run's seed; the draws come from its :data:`CALIBRATION_STREAM`.

    Returns
    -------
    dict
        ``batches``, and what :func:`calibrate_batchnorm` returns.
    """
    rng = np.random.default_rng([seed, CALIBRATION_STREAM])
    batches = []
    for _ in range(CALIBRATION_BATCHES):
        idx = rng.choice(n_samples, size=min(batch_size, n_samples), replace=False)
        batches.append(batch(rng, idx))
    return {"batches": len(batches), **calibrate_batchnorm(net, batches)}


def _json_or_text(value: str) -> Any:
    import json

    try:
        return json.loads(value)
    except (ValueError, TypeError):
        return value


def width_stride_of_architecture(architecture: Any) -> tuple[tuple[int, ...], int] | None:
    """``(width, out_stride)`` named by a detector's ``architecture`` metadata
    (``"CrossingSegNet(width=[16, 32, 48, 64], out_stride=4) ..."``), or None when it names none.
    Releases before 1.3.0 name no ``out_stride``: they are stride 4 ("logits at stride 4")."""
    import re

    found = re.search(r"CrossingSegNet\(width=\[([\d,\s]+)\](?:,\s*out_stride=(\d))?\)", str(architecture or ""))
    if not found:
        return None
    return tuple(int(v) for v in found.group(1).split(",")), int(found.group(2) or 4)


def _load_onnx(path: Path, fix: str) -> tuple[Any, dict[str, Any]]:
    """The ONNX model in ``path`` and its metadata (text values); a :class:`ModelError` ending in
    ``fix`` when it is not a readable ONNX model."""
    import onnx

    try:
        model = onnx.load(str(path))
    except Exception as exc:  # noqa: BLE001 - protobuf / IO errors of any kind: name the file
        raise ModelError(f"{path}: not a readable ONNX model ({type(exc).__name__}); {fix}") from None
    return model, {p.key: p.value for p in model.metadata_props}


def _not_this_kind(path: Path, meta: dict[str, Any], *, kind: str, why: str, fix: str) -> ModelError:
    """The error for an ONNX file that is not a ``kind`` export: it names the other kind when the
    metadata tells it (a classifier given as a detector, say), else ``why``."""
    from zebra_gis.models.runtime import MODEL_KINDS, model_kind

    found, evidence = model_kind({k: _json_or_text(v) for k, v in meta.items()})
    if found is not None and found != kind:
        why = f"it is a {MODEL_KINDS[found]} ({evidence})"
    return ModelError(f"{path}: not a zebra_gis {kind} export: {why}; {fix}")


def _state_from_graph(model: Any, net: CrossingSegNet | CropClassifier, path: Path) -> dict[str, torch.Tensor]:
    """``net``'s state dict with every convolution (and a ``fc`` linear layer) taken from the ONNX
    ``model``: folded convolutions and identity batch norms (see :func:`fold_batchnorm`).

    Convolutions are matched to the net's layers by their shape, stride and dilation, in graph
    order; a linear layer by its weight's shape (a ``Gemm`` node)."""
    from onnx import numpy_helper

    stride = f", out_stride={net.out_stride}" if hasattr(net, "out_stride") else ""
    label = f"{type(net).__name__}(width={list(net.width)}{stride})"
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    consts = {}
    for node in model.graph.node:  # some exporters store weights as Constant nodes
        if node.op_type == "Constant":
            for a in node.attribute:
                if a.name == "value":
                    consts[node.output[0]] = numpy_helper.to_array(a.t)
    tensors = {**consts, **inits}

    def signature(shape, stride, dilation) -> tuple:
        return tuple(int(v) for v in shape), int(stride), int(dilation)

    found: dict[tuple, list[tuple[Any, Any]]] = {}
    for node in model.graph.node:
        if node.op_type not in ("Conv", "Gemm"):
            continue
        attrs = {a.name: list(a.ints) for a in node.attribute if a.ints}
        w = tensors.get(node.input[1])
        b = tensors.get(node.input[2]) if len(node.input) > 2 else None
        if w is None:
            raise ModelError(f"{path}: layer {node.name!r} has no stored weights")
        if node.op_type == "Gemm":  # torch's Linear: y = x·Wᵀ + b (transB=1)
            trans_b = any(a.name == "transB" and a.i == 1 for a in node.attribute)
            sig = ("linear", tuple(int(v) for v in (w.shape if trans_b else w.T.shape)))
            w = w if trans_b else w.T
        else:
            sig = signature(w.shape, attrs.get("strides", [1])[0], attrs.get("dilations", [1])[0])
        found.setdefault(sig, []).append((w, b))
    fold_batchnorm(net)  # identity batch norms: their bias takes the folded shift
    state = {k: v.clone() for k, v in net.state_dict().items()}
    used: dict[tuple, int] = {}
    for name, mod in net.named_modules():
        if isinstance(mod, nn.Conv2d):
            sig = signature(mod.weight.shape, mod.stride[0], mod.dilation[0])
        elif isinstance(mod, nn.Linear):
            sig = ("linear", tuple(mod.weight.shape))
        else:
            continue
        k = used.get(sig, 0)
        if k >= len(found.get(sig, [])):
            shape = list(sig[1] if sig[0] == "linear" else sig[0])
            raise ModelError(f"{path}: no {'linear layer' if sig[0] == 'linear' else 'convolution'} of shape "
                             f"{shape} for layer {name} of {label}")
        w, b = found[sig][k]
        used[sig] = k + 1
        state[f"{name}.weight"] = torch.from_numpy(np.array(w, dtype=np.float32))
        bias = np.zeros(w.shape[0], np.float32) if b is None else np.array(b, dtype=np.float32).reshape(-1)
        if mod.bias is not None:
            state[f"{name}.bias"] = torch.from_numpy(bias)
        else:  # a ConvBNAct convolution: the folded shift is the identity batch norm's bias
            state[f"{name.rsplit('.', 1)[0]}.1.bias"] = torch.from_numpy(bias)
    extra = sum(len(v) for v in found.values()) - sum(used.values())
    if extra:
        raise ModelError(f"{path}: {extra} layer(s) left over after matching the layers of {label}")
    return state


def state_from_onnx(path: str | Path) -> tuple[dict[str, torch.Tensor], tuple[int, int, int, int], int]:
    """Read a :class:`CrossingSegNet` state dict back from an exported detector ONNX file.

    The exporter folds each batch norm into its convolution, so the state holds the folded
    convolutions and identity batch norms (see :func:`fold_batchnorm`): the net computes exactly
    the ONNX model's function in eval mode. Before fine-tuning it, give the batch norms data
    statistics with :func:`calibrate_batchnorm` (``train_detector`` does, for an ``.onnx`` init).

    Convolutions are matched to the net's layers by their shape, stride and dilation, in graph
    order (the encoder before the decoder).

    Parameters
    ----------
    path : path
        A detector ONNX written by ``train-detector`` / ``average-detectors`` (for instance the
        shipped ``zebra_gis/models/detector.onnx``).

    Returns
    -------
    state : dict
        ``state_dict()`` of a CrossingSegNet.
    width : tuple of int
        Its channels at strides 2, 4, 8, 16.
    out_stride : int
        Its logit stride (2 or 4).

    Raises
    ------
    ModelError
        If the file is not an ONNX model or not a CrossingSegNet detector export.
    """
    path = Path(path)
    fix = "give a detector .onnx (e.g. the shipped detector.onnx) or a .pt of --save-state"
    model, meta = _load_onnx(path, fix)
    found = width_stride_of_architecture(meta.get("architecture", ""))
    if not found:
        raise _not_this_kind(path, meta, kind="detector", fix=fix,
                             why="its metadata 'architecture' does not name a CrossingSegNet width and stride")
    width, out_stride = found
    if len(width) != 4:
        raise ModelError(f"{path}: architecture width {list(width)} does not have 4 entries")
    net = CrossingSegNet(width=width, out_stride=out_stride)
    return _state_from_graph(model, net, path), width, out_stride


def classifier_state_from_onnx(path: str | Path) -> tuple[dict[str, torch.Tensor], tuple[int, int, int, int]]:
    """Read a :class:`CropClassifier` state dict back from an exported classifier ONNX file.

    As :func:`state_from_onnx` for the detector: folded convolutions and identity batch norms, so
    that the net computes the ONNX model's function in eval mode (give the batch norms data
    statistics with :func:`calibrate_batchnorm` before fine-tuning; ``train_classifier`` does).

    Parameters
    ----------
    path : path
        A classifier ONNX written by ``train-classifier`` (for instance the shipped
        ``zebra_gis/models/classifier.onnx``).

    Returns
    -------
    state : dict
        ``state_dict()`` of a CropClassifier.
    width : tuple of int
        Its channels at strides 2, 4, 8, 16.

    Raises
    ------
    ModelError
        If the file is not an ONNX model or not a CropClassifier export.
    """
    import re

    path = Path(path)
    fix = "give a classifier .onnx written by train-classifier (e.g. the shipped classifier.onnx)"
    model, meta = _load_onnx(path, fix)
    found = re.search(r"CropClassifier\(width=\[([\d,\s]+)\]\)", str(meta.get("architecture", "")))
    if not found:
        raise _not_this_kind(path, meta, kind="classifier", fix=fix,
                             why="its metadata 'architecture' does not name a CropClassifier width")
    width = tuple(int(v) for v in found.group(1).split(","))
    if len(width) != 4:
        raise ModelError(f"{path}: architecture width {list(width)} does not have 4 entries")
    return _state_from_graph(model, CropClassifier(width=width), path), width


class SegExportWrapper(nn.Module):
    """Normalisation + net + ×``out_stride`` bilinear upsampling + sigmoid: float RGB NCHW (0–255) →
    probability map at the input resolution."""

    mean: torch.Tensor  # (buffers: registered in __init__)
    std: torch.Tensor

    def __init__(self, net: CrossingSegNet, mean: list[float], std: list[float]) -> None:
        super().__init__()
        self.net = net
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.net((x - self.mean) / self.std)
        y = F.interpolate(y, scale_factor=float(self.net.out_stride), mode="bilinear", align_corners=False)
        return torch.sigmoid(y)


class CropClassifier(nn.Module):
    """Small CNN → one logit (crossing vs not)."""

    def __init__(self, width: tuple[int, int, int, int] = (16, 32, 48, 64)) -> None:
        super().__init__()
        c1, c2, c3, c4 = width
        self.width = tuple(width)
        self.features = nn.Sequential(
            ConvBNAct(3, c1, 3, 2), ConvBNAct(c1, c1),
            ConvBNAct(c1, c2, 3, 2), ConvBNAct(c2, c2),
            ConvBNAct(c2, c3, 3, 2), ConvBNAct(c3, c3),
            ConvBNAct(c3, c4, 3, 2), ConvBNAct(c4, c4, dilation=2),
        )
        self.drop = nn.Dropout(0.2)
        self.fc = nn.Linear(c4, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.features(x).mean(dim=(2, 3))
        return self.fc(self.drop(f))[:, 0]


class ClsExportWrapper(nn.Module):
    """Normalisation + classifier + sigmoid: uint8-range float RGB NCHW → probability (N,)."""

    mean: torch.Tensor  # (buffers: registered in __init__)
    std: torch.Tensor

    def __init__(self, net: nn.Module, mean: list[float], std: list[float]) -> None:
        super().__init__()
        self.net = net
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net((x - self.mean) / self.std))
