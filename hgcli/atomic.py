"""Atomic output: every file hgcli writes appears whole or not at all.

Writers produce a temporary sibling (same folder, so the final rename stays on one file
system) and rename it over the target at the end; on any error the temporary is removed.
"""

from __future__ import annotations

import contextlib
import errno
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
    return HgcliError(f"cannot write {target}: {reason}", hint=write_hint(err.errno))


#: What fills up when a write fails: the disk, a file size limit, a quota.
FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})


def write_hint(code: int | None) -> str:
    """What to do about a failed write, by its errno."""
    if code in FULL_ERRNOS:
        return ("out of space (a full disk, a quota or a file size limit): free some, or "
                "write elsewhere, and run again; nothing was kept")
    return "check that the folder exists, is writable and has free space"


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


_RENAME_EXCHANGE = 2  # linux/fs.h


def exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``).

    False when the system or file system cannot (then nothing changed)."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    done = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE)
    if done == 0:
        return True
    errno = ctypes.get_errno()
    if errno in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: not on this file system
        return False
    raise OSError(errno, os.strerror(errno), str(b))


def replace_dir(new: Path, target: Path) -> None:
    """Put the folder ``new`` at ``target`` and remove what was there.

    An existing ``target`` is swapped with ``new`` in one step, so at every instant one of
    the two complete folders is at ``target``; the old one is then deleted from where
    ``new`` was. Where the swap is not available, the old folder is renamed aside first
    (:func:`recover` puts it back if the process dies between the two renames)."""
    if not target.exists():
        os.replace(new, target)
        return
    if exchange(new, target):
        shutil.rmtree(new, ignore_errors=True)
        return
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    os.replace(target, old)
    os.replace(new, target)
    shutil.rmtree(old, ignore_errors=True)


def recover(target: Path) -> list[Path]:
    """Clean what an interrupted writer left beside ``target``; returns what was removed.

    Call it only while holding ``target``'s lock (no writer is running): every temporary
    ``.NAME.*.tmp`` is then stale. A ``.NAME.old-PID`` is the previous complete folder of
    a writer killed between its two renames: it is put back when ``target`` is missing."""
    removed: list[Path] = []
    parent = target.parent
    if not parent.is_dir():
        return removed
    for old in sorted(parent.glob(f".{target.name}.old-*")):
        if not target.exists():
            os.replace(old, target)
            continue
        shutil.rmtree(old, ignore_errors=True)
        removed.append(old)
    stale = list(parent.glob(f".{target.name}.*.tmp"))
    if target.is_dir():
        stale += [p for p in target.rglob(".*.tmp") if not p.is_symlink()]
    for tmp in stale:
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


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
        replace_dir(tmp, target)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise _fail(target, err) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
