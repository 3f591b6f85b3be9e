"""Image backbones + FPN written in the project (torchvision cannot be imported here).

- :class:`SmallResNet`: a ResNet-style net for the CPU config (stem /2, stages /4, /8, /16).
- :class:`ResNet50`: torchvision's ResNet-50 layout (bottleneck blocks 3-4-6-3, stem /2,
  C2 /4 … C5 /32); parameter names follow torchvision's so a local torchvision-format
  state dict can be loaded with :func:`load_torchvision_resnet50`.
- :class:`FPN`: lateral 1x1 convs and a top-down pathway from the top level down to the
  lift stride, then a 3x3 smoothing conv: one feature map at ``lift_stride``.

Every module returns ``{stride: feature}`` dicts so the FPN can pick its levels.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from network.config import NetworkConfig

__all__ = ["FPN", "ImageEncoder", "ResNet50", "SmallResNet", "load_torchvision_resnet50", "make_norm"]


def make_norm(kind: str, channels: int) -> nn.Module:
    """BatchNorm2d or GroupNorm (groups of up to 8 channels dividing ``channels``)."""
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    groups = max(g for g in (8, 4, 2, 1) if channels % g == 0)
    return nn.GroupNorm(groups, channels)


class BasicBlock(nn.Module):
    """Two 3x3 convs with a residual connection (ResNet-18 style)."""

    def __init__(self, c_in: int, c_out: int, stride: int, norm: str):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = make_norm(norm, c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = make_norm(norm, c_out)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), make_norm(norm, c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        idt = x if self.downsample is None else self.downsample(x)
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + idt)


class Bottleneck(nn.Module):
    """1x1 - 3x3 - 1x1 bottleneck with expansion 4 (ResNet-50, stride on the 3x3)."""

    def __init__(self, c_in: int, width: int, stride: int, norm: str):
        super().__init__()
        c_out = width * 4
        self.conv1 = nn.Conv2d(c_in, width, 1, bias=False)
        self.bn1 = make_norm(norm, width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = make_norm(norm, width)
        self.conv3 = nn.Conv2d(width, c_out, 1, bias=False)
        self.bn3 = make_norm(norm, c_out)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), make_norm(norm, c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        idt = x if self.downsample is None else self.downsample(x)
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        return F.relu(self.bn3(self.conv3(y)) + idt)


class SmallResNet(nn.Module):
    """Stem 3x3/2 conv then three stages of BasicBlocks at /4, /8, /16.

    Input (B, 3, H, W) normalised image; output ``{2: (B, w0, H/2, W/2), 4: …, 8: …, 16: …}``.
    """

    def __init__(self, widths: tuple[int, ...], blocks: tuple[int, ...], norm: str):
        super().__init__()
        w0 = widths[0]
        self.stem = nn.Sequential(nn.Conv2d(3, w0, 3, 2, 1, bias=False), make_norm(norm, w0), nn.ReLU(inplace=True))
        stages = []
        c = w0
        for w, n in zip(widths[1:], blocks, strict=True):
            layers = [BasicBlock(c, w, 2, norm)] + [BasicBlock(w, w, 1, norm) for _ in range(n - 1)]
            stages.append(nn.Sequential(*layers))
            c = w
        self.stages = nn.ModuleList(stages)
        self.channels = {2: w0, 4: widths[1], 8: widths[2], 16: widths[3]}

    def forward(self, x: torch.Tensor) -> dict[int, torch.Tensor]:
        x = self.stem(x)
        out = {2: x}
        s = 2
        for stage in self.stages:
            x = stage(x)
            s *= 2
            out[s] = x
        return out


class ResNet50(nn.Module):
    """ResNet-50 (torchvision layout and parameter names, no classifier).

    Output ``{2: (B, 64, H/2, W/2) (after conv1, before max-pool), 4: C2 (256), 8: C3 (512),
    16: C4 (1024), 32: C5 (2048)}``.
    """

    def __init__(self, norm: str = "batch"):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = make_norm(norm, 64)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        c = 64
        for i, (width, n, stride) in enumerate(((64, 3, 1), (128, 4, 2), (256, 6, 2), (512, 3, 2)), start=1):
            layers = [Bottleneck(c, width, stride, norm)]
            c = width * 4
            layers += [Bottleneck(c, width, 1, norm) for _ in range(n - 1)]
            setattr(self, f"layer{i}", nn.Sequential(*layers))
        self.channels = {2: 64, 4: 256, 8: 512, 16: 1024, 32: 2048}

    def forward(self, x: torch.Tensor) -> dict[int, torch.Tensor]:
        x = F.relu(self.bn1(self.conv1(x)))
        out = {2: x}
        x = self.maxpool(x)
        for i, s in enumerate((4, 8, 16, 32), start=1):
            x = getattr(self, f"layer{i}")(x)
            out[s] = x
        return out


def load_torchvision_resnet50(backbone: ResNet50, path: str | Path) -> list[str]:
    """Load a local torchvision-format ResNet-50 state dict (e.g. ImageNet weights) into ``backbone``.

    The classifier (``fc.*``) is ignored. Returns the keys of ``backbone`` that the file
    did not provide (empty for a full ResNet-50 file).
    """
    state = torch.load(Path(path), map_location="cpu", weights_only=True)
    if "state_dict" in state:
        state = state["state_dict"]
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    missing, unexpected = backbone.load_state_dict(state, strict=False)
    if unexpected:
        raise ValueError(f"{path}: not a torchvision ResNet-50 state dict (unexpected keys, e.g. {unexpected[:3]})")
    return list(missing)


class FPN(nn.Module):
    """Top-down feature pyramid from the top level down to ``out_stride``.

    Args:
        in_channels: {stride: channels} of the backbone levels.
        out_stride: stride of the single output map (must be a backbone level).
        channels: output channels.
    Input ``{stride: (B, C_s, H/s, W/s)}``; output (B, channels, H/out_stride, W/out_stride).
    """

    def __init__(self, in_channels: dict[int, int], out_stride: int, channels: int, norm: str):
        super().__init__()
        if out_stride not in in_channels:
            raise ValueError(f"lift stride {out_stride} is not a backbone level {sorted(in_channels)}")
        self.strides = sorted((s for s in in_channels if s >= out_stride), reverse=True)  # top first
        self.lateral = nn.ModuleDict({str(s): nn.Conv2d(in_channels[s], channels, 1) for s in self.strides})
        self.smooth = nn.Sequential(
            nn.Conv2d(channels, channels, 3, 1, 1, bias=False), make_norm(norm, channels), nn.ReLU(inplace=True)
        )

    def forward(self, feats: dict[int, torch.Tensor]) -> torch.Tensor:
        x = self.lateral[str(self.strides[0])](feats[self.strides[0]])
        for s in self.strides[1:]:
            lat = self.lateral[str(s)](feats[s])
            # Export note: the target size is taken from the lateral map (static under tracing).
            x = F.interpolate(x, size=lat.shape[-2:], mode="bilinear", align_corners=False) + lat
        return self.smooth(x)


class ImageEncoder(nn.Module):
    """Backbone + FPN: (B, 3, H, W) images in [0, 1] -> (B, fpn_channels, H/s, W/s), s = lift_stride."""

    # ImageNet statistics (what torchvision-format weights expect).
    MEAN = (0.485, 0.456, 0.406)
    STD = (0.229, 0.224, 0.225)

    def __init__(self, cfg: NetworkConfig):
        super().__init__()
        if cfg.backbone == "small":
            self.backbone = SmallResNet(cfg.backbone_widths, cfg.backbone_blocks, cfg.norm)
        else:
            self.backbone = ResNet50(cfg.norm)
        self.fpn = FPN(self.backbone.channels, cfg.lift_stride, cfg.fpn_channels, cfg.norm)
        self.register_buffer("mean", torch.tensor(self.MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(self.STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = (images - self.mean.to(images.dtype)) / self.std.to(images.dtype)
        return self.fpn(self.backbone(x))
