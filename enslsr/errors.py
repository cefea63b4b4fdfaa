"""The project's exceptions: one small hierarchy, messages that name the bad value."""


class EnslsrError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(EnslsrError, ValueError):
    """A configuration or command-line value is out of range or inconsistent."""


class DatasetError(EnslsrError):
    """A dataset folder is missing, incomplete, corrupt or not what was asked for."""


class ArtifactError(EnslsrError):
    """A model or S-LSR artifact is corrupt, of an unknown format, or built on other data."""


class InputError(EnslsrError, ValueError):
    """An input image or latent vector has the wrong shape, dtype or values."""
