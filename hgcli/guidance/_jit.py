"""``jit``: numba's ``njit(cache=True)`` with the decorated function's type kept for mypy.

Compiled kernels are cached on disk (``__pycache__``), so only the first run after an
install or a change pays the compile time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

Fn = TypeVar("Fn", bound=Callable[..., Any])


def jit(fn: Fn) -> Fn:
    """Compile ``fn`` in nopython mode, cached on disk."""
    from numba import njit

    return cast(Fn, njit(cache=True)(fn))
