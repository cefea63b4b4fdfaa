"""The mapping module: a small convolutional VAE (encoder xi, decoder omega).

Sized for two CPU cores: the dataset's images are average-pooled to ``input_size`` (32 by
default), four stride-2 convolutions go down to 2 x 2, a 12-dimensional latent space, and
the mirror image up again with a sigmoid output, as in the LSR code but narrower.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional as F

from enslsr.errors import ConfigError


@dataclass(frozen=True)
class ModelConfig:
    """Shape of the mapping module."""

    image_size: int = 64  # side of the dataset's images in pixels
    input_size: int = 32  # side the network sees (images are average-pooled to it), % 16 == 0
    latent_dim: int = 12  # dimension of the latent space (12 in the LSR papers)
    width: int = 32  # channels of the first convolution; later ones double up to 4x
    hidden: int = 256  # width of the fully connected layer around the latent code
    batchnorm: bool = False  # batch normalisation after each hidden convolution (trains faster)

    def __post_init__(self) -> None:
        if self.input_size < 16 or self.input_size % 16:
            raise ConfigError(
                f"input_size must be a multiple of 16, >= 16; got {self.input_size}", "input_size"
            )
        if self.image_size < self.input_size or self.image_size % self.input_size:
            raise ConfigError(
                f"image_size {self.image_size} must be a multiple of input_size {self.input_size}"
            )
        for name in ("latent_dim", "width", "hidden"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}", name)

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
        self.side = cfg.input_size // 16
        self.pool = cfg.image_size // cfg.input_size
        flat = ch[-1] * self.side * self.side
        enc: list[nn.Module] = []
        for cin, cout in zip(ch[:-1], ch[1:]):
            enc += [nn.Conv2d(cin, cout, 4, 2, 1), *self._norm(cout), nn.LeakyReLU(0.2)]
        self.encoder = nn.Sequential(
            *enc, nn.Flatten(), nn.Linear(flat, cfg.hidden), nn.LeakyReLU(0.2)
        )
        self.to_stats = nn.Linear(cfg.hidden, 2 * cfg.latent_dim)
        self.from_latent = nn.Sequential(
            nn.Linear(cfg.latent_dim, cfg.hidden),
            nn.LeakyReLU(0.2),
            nn.Linear(cfg.hidden, flat),
            nn.LeakyReLU(0.2),
        )
        dec: list[nn.Module] = []
        rev = ch[::-1]
        for k, (cin, cout) in enumerate(zip(rev[:-1], rev[1:])):
            dec.append(nn.ConvTranspose2d(cin, cout, 4, 2, 1))
            last = k == len(rev) - 2
            dec += [nn.Sigmoid()] if last else [*self._norm(cout), nn.LeakyReLU(0.2)]
        self.decoder = nn.Sequential(*dec)

    def _norm(self, channels: int) -> list[nn.Module]:
        return [nn.BatchNorm2d(channels)] if self.cfg.batchnorm else []

    def shrink(self, x: torch.Tensor) -> torch.Tensor:
        """Images at the dataset's size -> the network's input size (average pooling)."""
        return F.avg_pool2d(x, self.pool) if self.pool > 1 else x

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, logvar) of images at the dataset's size."""
        mu, logvar = self.to_stats(self.encoder(self.shrink(x))).chunk(2, dim=1)
        return mu, logvar.clamp(-10.0, 10.0)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Images at the network's input size."""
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
