"""The per-user cache folder: the compiled C loop and the extracted FMUs."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir", "CACHE_ENV"]

#: Names the cache folder (default ``$XDG_CACHE_HOME/avis-cosim`` or ``~/.cache/avis-cosim``).
CACHE_ENV = "AVIS_COSIM_CACHE"


def cache_dir() -> Path:
    """The per-user cache folder (:data:`CACHE_ENV`, else the XDG cache home)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "avis-cosim"
