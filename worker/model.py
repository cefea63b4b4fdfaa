"""The mapping module: a convolutional VAE (encoder xi, decoder omega), two shapes.

* ``conv`` (images up to 64 px): sized for two CPU cores: the dataset's images are
  average-pooled to ``input_size`` (32 by default), four stride-2 convolutions go down to
  2 x 2, a 12-dimensional latent space, and the mirror image up again with a sigmoid
  output, as in the LSR code but narrower.
* ``resnet`` (128 and 256 px, the LSR papers' resolution): a small ResNet-style VAE like
  the LSR-v2 mapping modules: a stem convolution, one residual block per stride-2 stage
  down to 4 x 4 (channels doubling up to 8x ``width``), a fully connected layer with
  dropout (0.3) around the 12-dimensional latent space, and the mirror image up with
  nearest-neighbour upsampling and residual blocks.

:func:`model_for_size` picks the shape for an image size; :func:`resolve_device` turns
``auto`` / ``cpu`` / ``cuda`` into a torch device (auto: cuda when torch sees one).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional as F

from enslsr.defaults import DEVICES
from enslsr.errors import ConfigError

ARCHS = ("conv", "resnet")
RESNET_FROM = 128  # image sizes from which model_for_size picks the residual VAE
RESNET_DROPOUT = 0.3  # the LSR-v2 mapping modules' dropout


def resolve_device(name: str = "cpu") -> torch.device:
    """``auto`` (cuda when torch sees a CUDA device, else cpu), ``cpu`` or ``cuda``."""
    if name not in DEVICES:
        raise ConfigError(f"device must be one of {DEVICES}, got {name!r}", "device")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device cuda: torch sees no CUDA device here (try auto or cpu)", "device")
    return torch.device(name)


@dataclass(frozen=True)
class ModelConfig:
    """Shape of the mapping module."""

    image_size: int = 64  # side of the dataset's images in pixels
    input_size: int = 32  # side the network sees (images are average-pooled to it), % 16 == 0
    latent_dim: int = 12  # dimension of the latent space (12 in the LSR papers)
    width: int = 32  # channels of the first convolution; later ones double up to 4x
    hidden: int = 256  # width of the fully connected layer around the latent code
    batchnorm: bool = False  # batch normalisation after each hidden convolution (trains faster)
    arch: str = "conv"  # "conv" (4 stride-2 convolutions) or "resnet" (residual stages)
    dropout: float = 0.0  # dropout on the fully connected layers (resnet: 0.3)

    def __post_init__(self) -> None:
        if self.arch not in ARCHS:
            raise ConfigError(f"arch must be one of {ARCHS}, got {self.arch!r}", "arch")
        if self.input_size < 16 or self.input_size % 16:
            raise ConfigError(
                f"input_size must be a multiple of 16, >= 16; got {self.input_size}", "input_size"
            )
        if self.arch == "resnet" and self.input_size & (self.input_size - 1):
            raise ConfigError(
                f"the resnet input_size must be a power of two, got {self.input_size}",
                "input_size",
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"dropout must be in [0, 1), got {self.dropout}", "dropout")
        if self.image_size < self.input_size or self.image_size % self.input_size:
            raise ConfigError(
                f"image_size {self.image_size} must be a multiple of input_size {self.input_size}"
            )
        for name in ("latent_dim", "width", "hidden"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}", name)

    def to_dict(self) -> dict:
        """The fields as a dict; ``arch`` and ``dropout`` only where they are not the conv
        defaults, so the records of members trained before they existed stay equal."""
        d = asdict(self)
        if d["arch"] == "conv":
            del d["arch"]
        if d["dropout"] == 0.0:
            del d["dropout"]
        return d


def model_for_size(size: int, arch: str = "auto", **kw) -> ModelConfig:
    """The mapping module for images of ``size`` px: ``auto`` picks the conv VAE (pooled
    to 32 px) below 128 px and the residual VAE at the full size (dropout 0.3) from 128."""
    if arch == "auto":
        arch = "resnet" if size >= RESNET_FROM else "conv"
    if arch == "resnet":
        kw = {"input_size": size, "dropout": RESNET_DROPOUT, **kw}
    elif size < 32:
        kw = {"input_size": size, **kw}
    return ModelConfig(image_size=size, arch=arch, **kw)


def _channels(cfg: ModelConfig) -> list[int]:
    w = cfg.width
    return [3, w, 2 * w, 2 * w, 4 * w]


def _resnet_channels(cfg: ModelConfig) -> list[int]:
    """Channels after the stem and after each stride-2 stage (down to 4 x 4)."""
    stages = (cfg.input_size // 4).bit_length() - 1
    w = cfg.width
    return [w] + [min(w * 2**k, 8 * w) for k in range(stages)]


class ResBlock(nn.Module):
    """Two 3 x 3 convolutions and a shortcut (1 x 1 where the shape changes)."""

    def __init__(self, cin: int, cout: int, stride: int, norm) -> None:
        super().__init__()
        self.main = nn.Sequential(
            nn.Conv2d(cin, cout, 3, stride, 1),
            *norm(cout),
            nn.LeakyReLU(0.2),
            nn.Conv2d(cout, cout, 3, 1, 1),
            *norm(cout),
        )
        self.skip = (
            nn.Identity()
            if cin == cout and stride == 1
            else nn.Sequential(nn.Conv2d(cin, cout, 1, stride), *norm(cout))
        )
        self.act = nn.LeakyReLU(0.2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.main(x) + self.skip(x))


class VAE(nn.Module):
    """Convolutional VAE; ``encode`` gives (mu, logvar), ``decode`` images in [0, 1]."""

    def __init__(self, cfg: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.pool = cfg.image_size // cfg.input_size
        if cfg.arch == "resnet":
            self._build_resnet(cfg)
            return
        ch = _channels(cfg)
        self.side = cfg.input_size // 16
        self.top = ch[-1]
        flat = ch[-1] * self.side * self.side
        enc: list[nn.Module] = []
        for cin, cout in zip(ch[:-1], ch[1:]):
            enc += [nn.Conv2d(cin, cout, 4, 2, 1), *self._norm(cout), nn.LeakyReLU(0.2)]
        self.encoder = nn.Sequential(
            *enc, nn.Flatten(), nn.Linear(flat, cfg.hidden), nn.LeakyReLU(0.2), *self._drop()
        )
        self.to_stats = nn.Linear(cfg.hidden, 2 * cfg.latent_dim)
        self.from_latent = nn.Sequential(
            nn.Linear(cfg.latent_dim, cfg.hidden),
            nn.LeakyReLU(0.2),
            *self._drop(),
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

    def _build_resnet(self, cfg: ModelConfig) -> None:
        ch = _resnet_channels(cfg)
        self.side = 4
        self.top = ch[-1]
        flat = ch[-1] * 16
        enc: list[nn.Module] = [nn.Conv2d(3, ch[0], 3, 1, 1), nn.LeakyReLU(0.2)]
        enc += [ResBlock(a, b, 2, self._norm) for a, b in zip(ch[:-1], ch[1:])]
        self.encoder = nn.Sequential(
            *enc, nn.Flatten(), nn.Linear(flat, cfg.hidden), nn.LeakyReLU(0.2), *self._drop()
        )
        self.to_stats = nn.Linear(cfg.hidden, 2 * cfg.latent_dim)
        self.from_latent = nn.Sequential(
            nn.Linear(cfg.latent_dim, cfg.hidden),
            nn.LeakyReLU(0.2),
            *self._drop(),
            nn.Linear(cfg.hidden, flat),
            nn.LeakyReLU(0.2),
        )
        dec: list[nn.Module] = []
        rev = ch[::-1]
        for a, b in zip(rev[:-1], rev[1:]):
            dec += [nn.Upsample(scale_factor=2, mode="nearest"), ResBlock(a, b, 1, self._norm)]
        dec += [nn.Conv2d(ch[0], 3, 3, 1, 1), nn.Sigmoid()]
        self.decoder = nn.Sequential(*dec)

    def _norm(self, channels: int) -> list[nn.Module]:
        return [nn.BatchNorm2d(channels)] if self.cfg.batchnorm else []

    def _drop(self) -> list[nn.Module]:
        return [nn.Dropout(self.cfg.dropout)] if self.cfg.dropout > 0 else []

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def shrink(self, x: torch.Tensor) -> torch.Tensor:
        """Images at the dataset's size -> the network's input size (average pooling)."""
        return F.avg_pool2d(x, self.pool) if self.pool > 1 else x

    def encode(self, x: torch.Tensor, shrunk: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, logvar) of images at the dataset's size (``shrunk``: already pooled to the
        network's input size by :meth:`shrink`, as training pools its dataset once)."""
        if self.cfg.arch == "resnet":
            # to_tensor's permuted (channels-last) images corrupt the CPU heap in the
            # residual stages' backward pass (torch 2.13): the network reads them contiguous
            x = x.contiguous()
        h = x if shrunk else self.shrink(x)
        mu, logvar = self.to_stats(self.encoder(h)).chunk(2, dim=1)
        return mu, logvar.clamp(-10.0, 10.0)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Images at the network's input size."""
        h = self.from_latent(z).view(-1, self.top, self.side, self.side)
        return self.decoder(h)

    def forward(self, x: torch.Tensor, shrunk: bool = False):
        mu, logvar = self.encode(x, shrunk)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if self.training else mu
        return self.decode(z), mu, logvar, z


def to_tensor(images) -> torch.Tensor:
    """uint8 (N, H, W, 3) images -> float (N, 3, H, W) in [0, 1]."""
    t = torch.as_tensor(images)
    return t.permute(0, 3, 1, 2).float().div_(255.0)
