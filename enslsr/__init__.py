"""ENS-LSR: ensemble latent space roadmaps for visual action planning, over Eclipse Zenoh."""

__version__ = "0.1.0"
