"""Atomic output: every file hgcli writes appears whole or not at all.

Writers produce a temporary sibling (same folder, so the final rename stays on one file
system) and rename it over the target at the end; on any error the temporary is removed.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from hgcli.errors import HgcliError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fail(target: Path, err: OSError) -> HgcliError:
    blocking = next((p for p in target.parents if p.is_file()), None)
    if blocking is not None:  # mkdir's own words ("File exists") would mislead here
        return HgcliError(f"cannot write {target}: {blocking} is a file, not a folder",
                          hint="choose another output path")
    reason = err.strerror or str(err)
    return HgcliError(f"cannot write {target}: {reason}",
                      hint="check that the folder exists, is writable and has free space")


@contextlib.contextmanager
def atomic_path(target: Path | str) -> Iterator[Path]:
    """Yield a temporary file path; rename it to ``target`` when the block succeeds."""
    target = Path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                                        dir=target.parent)
        # mkstemp makes owner-only files; give the result the permissions open() would.
        os.fchmod(fd, 0o666 & ~_umask())
        os.close(fd)
    except OSError as err:
        raise _fail(target, err) from None
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.replace(tmp, target)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise _fail(target, err) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes(target: Path | str, data: bytes) -> None:
    """Write ``data`` to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


def write_text(target: Path | str, text: str) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically."""
    write_bytes(target, text.encode("utf-8"))


@contextlib.contextmanager
def atomic_dir(target: Path | str, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder; it replaces ``target`` when the block succeeds.

    An existing ``target`` is an error unless ``overwrite``; then it is replaced only after
    the new folder is complete.
    """
    target = Path(target)
    if target.exists() and not overwrite:
        raise HgcliError(f"{target} already exists", hint="choose another --out or pass --force")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
        tmp.chmod(0o777 & ~_umask())  # mkdtemp is owner-only; a session is for sharing
    except OSError as err:
        raise _fail(target, err) from None
    try:
        yield tmp
        if target.exists():
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            os.replace(target, old)
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise _fail(target, err) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
