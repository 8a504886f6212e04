"""Network definitions (torch) of the crossing detector and the verification classifier.

Only imported by the training code (``torch`` is an optional dependency, extra ``[train]``).

* :class:`CrossingSegNet` — a light U-Net-like fully-convolutional net: stride-2 stem, depthwise-
  separable residual blocks down to stride 16 (with dilated blocks for context), a decoder back to
  stride 2 with skip connections, and a 1-channel head giving crossing-mask logits at stride 2.
  The exported ONNX graph appends a sigmoid and a ×2 bilinear upsampling, so the model outputs a
  probability map at the input resolution.
* :class:`CropClassifier` — a small CNN with global average pooling giving one logit.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812

__all__ = ["CrossingSegNet", "CropClassifier", "SegExportWrapper", "ClsExportWrapper", "count_params"]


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


class DSBlock(nn.Module):
    """Depthwise-separable residual block: dw3x3 (stride/dilation) → pw1x1 → (+ shortcut)."""

    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1) -> None:
        super().__init__()
        self.dw = ConvBNAct(cin, cin, 3, stride, groups=cin, dilation=dilation)
        self.pw = ConvBNAct(cin, cout, 1, act=False)
        self.short = None
        if stride != 1 or cin != cout:
            self.short = nn.Sequential(
                nn.AvgPool2d(stride) if stride > 1 else nn.Identity(), ConvBNAct(cin, cout, 1, act=False)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.pw(self.dw(x))
        s = x if self.short is None else self.short(x)
        return F.relu(y + s)


class CrossingSegNet(nn.Module):
    """Light segmentation net; logits at stride 2 of the input.

    Parameters
    ----------
    width : tuple of int
        Channels at strides 2, 4, 8, 16.
    """

    def __init__(self, width: tuple[int, int, int, int] = (16, 32, 64, 96)) -> None:
        super().__init__()
        c1, c2, c3, c4 = width
        self.width = tuple(width)
        self.stem = nn.Sequential(ConvBNAct(3, c1, 3, 2), DSBlock(c1, c1))                  # /2
        self.enc2 = nn.Sequential(DSBlock(c1, c2, 2), DSBlock(c2, c2))                      # /4
        self.enc3 = nn.Sequential(DSBlock(c2, c3, 2), DSBlock(c3, c3), DSBlock(c3, c3, dilation=2))  # /8
        self.enc4 = nn.Sequential(DSBlock(c3, c4, 2), DSBlock(c4, c4, dilation=2),
                                  DSBlock(c4, c4, dilation=4), DSBlock(c4, c4, dilation=2))  # /16
        self.dec3 = nn.Sequential(ConvBNAct(c4 + c3, c3, 1), DSBlock(c3, c3))
        self.dec2 = nn.Sequential(ConvBNAct(c3 + c2, c2, 1), DSBlock(c2, c2))
        self.dec1 = nn.Sequential(ConvBNAct(c2 + c1, c1, 1), DSBlock(c1, c1))
        self.head = nn.Conv2d(c1, 1, 1)
        nn.init.constant_(self.head.bias, -3.0)

    @staticmethod
    def _up(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s1 = self.stem(x)
        s2 = self.enc2(s1)
        s3 = self.enc3(s2)
        s4 = self.enc4(s3)
        d3 = self.dec3(torch.cat([self._up(s4, s3), s3], 1))
        d2 = self.dec2(torch.cat([self._up(d3, s2), s2], 1))
        d1 = self.dec1(torch.cat([self._up(d2, s1), s1], 1))
        return self.head(d1)


class SegExportWrapper(nn.Module):
    """Normalisation + net + sigmoid + ×2 upsampling: uint8-range float RGB NCHW → probability map."""

    def __init__(self, net: nn.Module, mean: list[float], std: list[float]) -> None:
        super().__init__()
        self.net = net
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.net((x - self.mean) / self.std)
        y = F.interpolate(y, scale_factor=2.0, mode="bilinear", align_corners=False)
        return torch.sigmoid(y)


class CropClassifier(nn.Module):
    """Small CNN → one logit (crossing vs not)."""

    def __init__(self, width: tuple[int, int, int, int] = (16, 32, 64, 96)) -> None:
        super().__init__()
        c1, c2, c3, c4 = width
        self.width = tuple(width)
        self.features = nn.Sequential(
            ConvBNAct(3, c1, 3, 2), DSBlock(c1, c1),
            DSBlock(c1, c2, 2), DSBlock(c2, c2),
            DSBlock(c2, c3, 2), DSBlock(c3, c3),
            DSBlock(c3, c4, 2), DSBlock(c4, c4, dilation=2),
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
