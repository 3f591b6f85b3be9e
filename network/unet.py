"""UNet keypoint head on the BEV map (paper Sec. III-B).

Encoder: five levels of widths ``(8, 16, 32, 64, 128)`` (4 downsamplings, the last at
H/16). Two decoders (``W_pos`` and ``W_valid``), each with four bilinear upsamplings and
skip concatenation back to ``8 x H x W`` and a 1x1 conv to one channel. Descriptors: the
five encoder maps upsampled to H x W and concatenated (8+16+32+64+128 = 248 channels).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from network.backbone import make_norm

__all__ = ["UNetHead"]


def _conv_block(c_in: int, c_out: int, norm: str) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, 1, 1, bias=False),
        make_norm(norm, c_out),
        nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False),
        make_norm(norm, c_out),
        nn.ReLU(inplace=True),
    )


def _up(x: torch.Tensor, size) -> torch.Tensor:
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


class _Decoder(nn.Module):
    def __init__(self, widths: tuple[int, ...], norm: str):
        super().__init__()
        # Level k (from the top) fuses the upsampled deeper map with encoder level k.
        self.blocks = nn.ModuleList(
            _conv_block(widths[k + 1] + widths[k], widths[k], norm) for k in reversed(range(len(widths) - 1))
        )
        self.out = nn.Conv2d(widths[0], 1, 1)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        x = feats[-1]
        for block, skip in zip(self.blocks, reversed(feats[:-1]), strict=True):
            x = block(torch.cat([_up(x, skip.shape[-2:]), skip], dim=1))
        return self.out(x)


class UNetHead(nn.Module):
    """BEV (B, C_in, H, W) -> ``w_pos`` (B, 1, H, W) logits, ``w_valid`` (B, 1, H, W) in [0, 1],
    ``desc`` (B, sum(widths), H, W). H and W must be multiples of 16."""

    def __init__(self, in_channels: int, widths: tuple[int, ...] = (8, 16, 32, 64, 128), norm: str = "batch"):
        super().__init__()
        self.widths = tuple(widths)
        encs = []
        c = in_channels
        for w in self.widths:
            encs.append(_conv_block(c, w, norm))
            c = w
        self.encoders = nn.ModuleList(encs)
        self.pos_decoder = _Decoder(self.widths, norm)
        self.valid_decoder = _Decoder(self.widths, norm)

    def forward(self, bev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        H, W = bev.shape[-2:]
        if H % 16 or W % 16:
            raise ValueError(f"BEV map {H}x{W} must be a multiple of 16")
        feats = []
        x = bev
        for k, enc in enumerate(self.encoders):
            if k > 0:
                x = F.max_pool2d(x, 2)
            x = enc(x)
            feats.append(x)  # level k: (B, widths[k], H / 2^k, W / 2^k)
        w_pos = self.pos_decoder(feats)  # (B, 1, H, W) logits
        w_valid = torch.sigmoid(self.valid_decoder(feats))  # (B, 1, H, W)
        desc = torch.cat([feats[0]] + [_up(f, (H, W)) for f in feats[1:]], dim=1)  # (B, 248, H, W)
        return w_pos, w_valid, desc
