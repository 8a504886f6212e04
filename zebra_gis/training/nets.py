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

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812

from zebra_gis.errors import ModelError

__all__ = ["CrossingSegNet", "CropClassifier", "SegExportWrapper", "ClsExportWrapper", "count_params",
           "stride_of_state", "width_of_state"]


def count_params(model: nn.Module) -> int:
    """Number of trainable parameters."""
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
        nn.init.constant_(self.head.bias, -3.0)
        if self.out_stride == 2:
            self.dec1 = nn.Sequential(ConvBNAct(c2 + c1, c1, 1), ConvBNAct(c1, c1))
            self.head1 = nn.Conv2d(c1, 1, 1)
            nn.init.zeros_(self.head1.weight)
            nn.init.zeros_(self.head1.bias)

    @staticmethod
    def _up(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)

    # per convolution: the width indices (0-3 = c1..c4, None = RGB / the 1-channel head) of its
    # input channel groups (decoder inputs are concatenations) and of its output channels
    _LAYERS = {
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

    Raises
    ------
    ModelError
        If ``state`` is not a CrossingSegNet state dict.
    """
    try:
        return tuple(int(state[k].shape[0]) for k in ("stem.0.weight", "enc2.0.0.weight", "enc3.0.0.weight",
                                                        "enc4.0.0.weight"))  # type: ignore[return-value]
    except (KeyError, AttributeError, IndexError):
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


class SegExportWrapper(nn.Module):
    """Normalisation + net + ×``out_stride`` bilinear upsampling + sigmoid: float RGB NCHW (0–255) →
    probability map at the input resolution."""

    def __init__(self, net: nn.Module, mean: list[float], std: list[float]) -> None:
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

    def __init__(self, net: nn.Module, mean: list[float], std: list[float]) -> None:
        super().__init__()
        self.net = net
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net((x - self.mean) / self.std))
