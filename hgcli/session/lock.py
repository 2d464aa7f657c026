"""One writer per session: an advisory lock every stage that writes takes first.

Two runs on one session used to interleave their files (a report of *pass* over another
run's *failed* results, a trajectory torn between two ``guide``). The lock is an ``fcntl``
``flock`` on ``.NAME.lock`` beside the session folder ``NAME``: beside it, not in it, so it
also guards a session that does not exist yet (``ingest``) and survives the rename that
replaces the folder whole. The kernel releases it when its holder exits, however it
exits, so a crashed run never leaves a session locked; the file itself holds the holder's
PID for the message a second writer gets, and is removed as the holder leaves (a killed
holder leaves it, unlocked). Taking the lock also cleans what a killed
writer left (temporaries, or an old folder renamed aside: :func:`hgcli.atomic.recover`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from hgcli.errors import SessionError


def lock_path(session_dir: Path | str) -> Path:
    """Where the lock of ``session_dir`` lives (beside it)."""
    d = Path(session_dir).absolute()
    return d.parent / f".{d.name}.lock"


def holder(session_dir: Path | str) -> int | None:
    """The PID written by the last process that took the lock, if any."""
    try:
        text = lock_path(session_dir).read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    return int(text) if text.isdigit() else None


@contextlib.contextmanager
def session_lock(session_dir: Path | str, *, wait: bool = False) -> Iterator[Path]:
    """Hold the session's lock for the block; yields the lock file's path.

    Without ``wait`` a session in use is a SessionError naming the PID that holds it; with
    ``wait`` the call blocks until that process is done.
    """
    path = lock_path(session_dir)
    while True:
        fd = _open(path, session_dir)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not wait:
                os.close(fd)
                pid = holder(session_dir)
                who = f"PID {pid}" if pid else "another process"
                raise SessionError(f"{Path(session_dir)}: the session is in use by {who}",
                                   hint="wait until it is done, or pass --wait") from None
            fcntl.flock(fd, fcntl.LOCK_EX)
        if _same_file(fd, path):
            break
        os.close(fd)  # the holder removed the file as it left: lock the new one
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        from hgcli.atomic import recover

        recover(Path(session_dir))  # no writer runs: what a killed one left is stale
        yield path
    finally:
        # Removed while still held, so the folder is left as it was; a waiter on the old
        # file sees it is gone (above) and takes the lock on a new one.
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(fd)  # releases the lock


def _open(path: Path, session_dir: Path | str) -> int:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except OSError as err:
        raise SessionError(f"{Path(session_dir)}: cannot create its lock {path} "
                           f"({err.strerror or err})",
                           hint="check that the session's folder is writable") from None


def _same_file(fd: int, path: Path) -> bool:
    try:
        st = path.stat()
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)
