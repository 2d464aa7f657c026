"""``jit``: numba's ``njit(cache=True)`` with the decorated function's type kept for mypy,
and where the compiled kernels are cached.

Kernels are cached on disk, so only the first run after an install or a change pays the
compile time (``hgcli warmup`` pays it at set-up: :mod:`hgcli.guidance.warmup`). numba
caches next to the source (``hgcli/guidance/__pycache__``) when it can write there; when
it cannot (a read-only site-packages), :func:`kernel_cache_dir` points ``NUMBA_CACHE_DIR``
at the user's cache folder (``$XDG_CACHE_HOME/hgcli/numba``, else
``~/.cache/hgcli/numba``) before numba loads, so the cache lives somewhere known, and the
cheap "must compile" check of the warm-up looks there.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

Fn = TypeVar("Fn", bound=Callable[..., Any])
HERE = Path(__file__).resolve().parent


def _writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (made if missing): tried, not guessed
    from permission bits, which root ignores and read-only mounts do not show."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def user_cache_dir() -> Path:
    """The user's cache folder for hgcli (XDG)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hgcli"


def kernel_cache_dir() -> Path:
    """The folder that holds this package's compiled kernels, set up for numba.

    ``NUMBA_CACHE_DIR`` when the user set it; else ``__pycache__`` beside the kernels when
    writable; else the user's cache folder, which then becomes ``NUMBA_CACHE_DIR``. numba
    keeps the kernels of ``.../guidance/x.py`` in ``NUMBA_CACHE_DIR/guidance_SHA1`` (the
    SHA-1 of the folder's absolute path, so two installs never share files).
    """
    given = os.environ.get("NUMBA_CACHE_DIR")
    if not given:
        if _writable(HERE / "__pycache__"):
            return HERE / "__pycache__"
        given = str(user_cache_dir() / "numba")
        os.environ["NUMBA_CACHE_DIR"] = given
        numba = sys.modules.get("numba")
        if numba is not None:  # loaded before us: its config read the environment already
            numba.config.CACHE_DIR = given
    folder = Path(__file__).absolute().parent  # absolute, not resolved: as numba does
    digest = hashlib.sha1(str(folder).encode()).hexdigest()
    return Path(given) / f"{folder.name}_{digest}"


_configured: list[Path] = []


def jit(fn: Fn) -> Fn:
    """Compile ``fn`` in nopython mode, cached on disk (see :func:`kernel_cache_dir`)."""
    if not _configured:
        _configured.append(kernel_cache_dir())
    from numba import njit

    return cast(Fn, njit(cache=True)(fn))
