"""torch modules of :mod:`fogsim.learn.translator` (imported only when a network is built).

Both networks share one image backbone (a 4-level U-Net on the clear sRGB image alone) and one
density-conditioned head (FiLM, Perez et al. 2018, of the backbone's full-resolution features by
an embedding of the normalised log-extinction). They differ only in what the head predicts:

* :class:`StructuredTranslator` -- a per-pixel log-distance from the *unconditioned* features (a
  ray distance is a property of the scene, not of the fog: so the transmittance
  :math:`t = e^{-\\beta d}` falls with the requested density at every pixel, whatever the
  weights), a global airlight from the pooled bottleneck and the embedding, and a residual from
  the FiLM head, composed by :func:`fogsim.learn.translator.compose_translation`;
* :class:`BaselineTranslator` -- the foggy sRGB image directly (a sigmoid of the FiLM head).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, padding=1), nn.ReLU(inplace=True),
                         nn.Conv2d(c_out, c_out, 3, padding=1), nn.ReLU(inplace=True))


class UNetBackbone(nn.Module):
    """Encoder (``len(widths) - 1`` 2x2 max-pools) and decoder (bilinear 2x upsampling, skip
    concatenation); returns the full-resolution features and the bottleneck."""

    def __init__(self, widths: tuple[int, ...]) -> None:
        super().__init__()
        self.widths = tuple(int(w) for w in widths)
        self.enc = nn.ModuleList()
        c = 3
        for w in self.widths:
            self.enc.append(_block(c, w))
            c = w
        self.dec = nn.ModuleList(_block(self.widths[i + 1] + self.widths[i], self.widths[i])
                                 for i in reversed(range(len(self.widths) - 1)))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        skips = []
        for i, block in enumerate(self.enc):
            if i:
                x = F.max_pool2d(x, 2)
            x = block(x)
            skips.append(x)
        bottleneck = x
        for block, skip in zip(self.dec, reversed(skips[:-1])):
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], dim=1))
        return x, bottleneck


class Conditioning(nn.Module):
    """Embedding of the normalised log-extinction (B,) -> (B, dim)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(1, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim),
                                 nn.ReLU(inplace=True))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z.view(-1, 1))


class FiLMHead(nn.Module):
    """``conv3x3 -> FiLM(embedding) -> ReLU -> conv1x1`` to ``c_out`` channels."""

    def __init__(self, c_in: int, cond_dim: int, c_out: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_in, 3, padding=1)
        self.film = nn.Linear(cond_dim, 2 * c_in)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)
        self.out = nn.Conv2d(c_in, c_out, 1)

    def forward(self, feats: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:
        gamma, shift = self.film(emb).chunk(2, dim=1)
        h = self.conv(feats) * (1.0 + gamma[..., None, None]) + shift[..., None, None]
        return self.out(F.relu(h))


class StructuredTranslator(nn.Module):
    """Clear sRGB (B, 3, H, W) in [0, 1] and the normalised log-extinction (B,) -> the raw
    log-distance (B, 1, H, W), the linear airlight (B, 3) and the raw residual (B, 3, H, W)."""

    kind = "structured"

    def __init__(self, widths: tuple[int, ...], cond_dim: int, log_d_bounds: tuple[float, float],
                 log_d_init: float) -> None:
        super().__init__()
        self.backbone = UNetBackbone(widths)
        self.cond = Conditioning(cond_dim)
        c0, cb = self.backbone.widths[0], self.backbone.widths[-1]
        self.distance = nn.Conv2d(c0, 1, 1)
        lo, hi = log_d_bounds
        frac = min(max((log_d_init - lo) / (hi - lo), 1e-3), 1 - 1e-3)
        nn.init.constant_(self.distance.bias, math.log(frac / (1.0 - frac)))  # sigmoid^-1
        self.residual = FiLMHead(c0, cond_dim, 3)
        self.airlight = nn.Sequential(nn.Linear(cb + cond_dim, 64), nn.ReLU(inplace=True),
                                      nn.Linear(64, 3))
        nn.init.constant_(self.airlight[-1].bias, 0.5)  # sigmoid(0.5) = 0.62: a bright sky

    def forward(self, clear_srgb: torch.Tensor, z: torch.Tensor):
        feats, bottleneck = self.backbone(clear_srgb)
        emb = self.cond(z)
        pooled = bottleneck.mean(dim=(2, 3))
        airlight = torch.sigmoid(self.airlight(torch.cat([pooled, emb], dim=1)))
        return self.distance(feats), airlight, self.residual(feats, emb)


class BaselineTranslator(nn.Module):
    """The same backbone and FiLM head predicting the foggy sRGB image (B, 3, H, W) directly."""

    kind = "baseline"

    def __init__(self, widths: tuple[int, ...], cond_dim: int) -> None:
        super().__init__()
        self.backbone = UNetBackbone(widths)
        self.cond = Conditioning(cond_dim)
        self.head = FiLMHead(self.backbone.widths[0], cond_dim, 3)

    def forward(self, clear_srgb: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        feats, _ = self.backbone(clear_srgb)
        return torch.sigmoid(self.head(feats, self.cond(z)))


class PatchDiscriminator(nn.Module):
    """PatchGAN (Isola et al. 2017) on a foggy sRGB image plus a constant plane of the
    normalised log-extinction: three stride-2 4x4 convolutions, one logit per patch."""

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(4, width, 4, stride=2, padding=1), nn.LeakyReLU(0.2, inplace=True),
            nn.Conv2d(width, 2 * width, 4, stride=2, padding=1), nn.LeakyReLU(0.2, inplace=True),
            nn.Conv2d(2 * width, 2 * width, 4, stride=2, padding=1), nn.LeakyReLU(0.2, inplace=True),
            nn.Conv2d(2 * width, 1, 3, padding=1))

    def forward(self, foggy_srgb: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        plane = z.view(-1, 1, 1, 1).expand(-1, 1, *foggy_srgb.shape[-2:])
        return self.net(torch.cat([foggy_srgb, plane.to(foggy_srgb.dtype)], dim=1))
