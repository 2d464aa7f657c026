"""Small file helpers shared by the writers."""

from __future__ import annotations

import os
from pathlib import Path


def make_readable(path: Path) -> None:
    """Give a temporary file (``mkstemp`` creates 0600) a new file's usual permissions."""
    mask = os.umask(0)
    os.umask(mask)
    path.chmod(0o666 & ~mask)
