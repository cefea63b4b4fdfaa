"""The mapping module: a small convolutional VAE (encoder xi, decoder omega).

Sized for two CPU cores: four stride-2 convolutions down to 4 x 4, a 12-dimensional latent
space, and the mirror image up again with a sigmoid output, as in the LSR code but
narrower and for 64 x 64 inputs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from enslsr.errors import ConfigError


@dataclass(frozen=True)
class ModelConfig:
    """Shape of the mapping module."""

    image_size: int = 64  # input side in pixels, a multiple of 16
    latent_dim: int = 12  # dimension of the latent space (12 in the LSR papers)
    width: int = 32  # channels of the first convolution; later ones double up to 4x
    hidden: int = 256  # width of the fully connected layer around the latent code

    def __post_init__(self) -> None:
        if self.image_size < 16 or self.image_size % 16:
            raise ConfigError(f"image_size must be a multiple of 16, >= 16; got {self.image_size}")
        for name in ("latent_dim", "width", "hidden"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")

    def to_dict(self) -> dict:
        return asdict(self)


def _channels(cfg: ModelConfig) -> list[int]:
    w = cfg.width
    return [3, w, 2 * w, 2 * w, 4 * w]


class VAE(nn.Module):
    """Convolutional VAE; ``encode`` gives (mu, logvar), ``decode`` images in [0, 1]."""

    def __init__(self, cfg: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        ch = _channels(cfg)
        self.side = cfg.image_size // 16
        flat = ch[-1] * self.side * self.side
        enc: list[nn.Module] = []
        for cin, cout in zip(ch[:-1], ch[1:]):
            enc += [nn.Conv2d(cin, cout, 4, 2, 1), nn.LeakyReLU(0.2)]
        self.encoder = nn.Sequential(
            *enc, nn.Flatten(), nn.Linear(flat, cfg.hidden), nn.LeakyReLU(0.2)
        )
        self.to_stats = nn.Linear(cfg.hidden, 2 * cfg.latent_dim)
        self.from_latent = nn.Sequential(
            nn.Linear(cfg.latent_dim, cfg.hidden), nn.LeakyReLU(0.2),
            nn.Linear(cfg.hidden, flat), nn.LeakyReLU(0.2),
        )
        dec: list[nn.Module] = []
        rev = ch[::-1]
        for k, (cin, cout) in enumerate(zip(rev[:-1], rev[1:])):
            dec.append(nn.ConvTranspose2d(cin, cout, 4, 2, 1))
            dec.append(nn.LeakyReLU(0.2) if k < len(rev) - 2 else nn.Sigmoid())
        self.decoder = nn.Sequential(*dec)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logvar = self.to_stats(self.encoder(x)).chunk(2, dim=1)
        return mu, logvar.clamp(-10.0, 10.0)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        h = self.from_latent(z).view(-1, _channels(self.cfg)[-1], self.side, self.side)
        return self.decoder(h)

    def forward(self, x: torch.Tensor):
        mu, logvar = self.encode(x)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if self.training else mu
        return self.decode(z), mu, logvar, z


def to_tensor(images) -> torch.Tensor:
    """uint8 (N, H, W, 3) images -> float (N, 3, H, W) in [0, 1]."""
    t = torch.as_tensor(images)
    return t.permute(0, 3, 1, 2).float().div_(255.0)
