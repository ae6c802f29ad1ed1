"""fibrejax: differentiable DEM-CFD for gas-fluidized beds of flexible fibres."""
from importlib import metadata as _metadata

from .precision import set_precision, get_precision  # noqa: F401

try:
    __version__ = _metadata.version("fibrejax")   # pyproject.toml's version, as installed
except _metadata.PackageNotFoundError:            # a source tree on sys.path, not installed
    __version__ = "0+unknown"
