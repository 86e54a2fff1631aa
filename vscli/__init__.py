"""vscli: offline implementation and evaluation of 3D feature-based sampled-data visual tracking.

The command line is in :mod:`vscli.cli`; everything else is a library importable without it.
Data flows recordings -> tracking -> estimation -> control -> simulation; evaluation and report
read the tables the others write.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("vscli")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
