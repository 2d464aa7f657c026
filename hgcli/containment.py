"""Paths named by files stay inside the folder they belong to.

A manifest, an MCAP attachment or a ground-truth table names files by relative path. A
crafted or damaged file could name ``../../x`` or ``/etc/passwd``, or a session could hold a
symbolic link that leads out of it; hgcli would then read or overwrite files the user
never gave it. Every such path goes through :func:`relative_path` (the text alone) or
:func:`inside` (the text, and where it really leads on disk) before it is opened.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from hgcli.errors import HgcliError

_HINT = "the file is damaged or crafted: re-create it with hgcli instead of using it"


def relative_path(rel: str, where: str, *, error: type[HgcliError] = HgcliError
                  ) -> PurePosixPath:
    """``rel`` as a plain relative POSIX path, or ``error`` naming ``where``.

    Refused: empty names, absolute paths, ``..`` or ``.`` parts, backslashes (a Windows
    separator would mean something else on another machine) and NUL characters.
    """
    text = str(rel)
    parts = text.split("/")
    bad = (not text or text.startswith("/") or "\\" in text or "\0" in text
           or any(p in ("", ".", "..") for p in parts))
    if bad:
        raise error(f"{where}: the path {text!r} is not a plain relative path inside the "
                    "session (no '..', no absolute path)", hint=_HINT)
    return PurePosixPath(text)


def inside(root: Path | str, rel: str, where: str, *,
           error: type[HgcliError] = HgcliError) -> Path:
    """``root / rel``, refused unless it stays inside ``root`` once links are followed.

    ``rel`` must pass :func:`relative_path`; then every symbolic link on the way is
    followed, and the place it leads to must still lie within ``root`` (itself resolved,
    so a session reached through a link is fine). The file need not exist.
    """
    base = Path(root)
    path = base / relative_path(rel, where, error=error)
    try:
        real_root, real = base.resolve(), path.resolve()
    except (OSError, RuntimeError) as err:  # a loop of links
        raise error(f"{where}: {path} cannot be resolved ({err})", hint=_HINT) from None
    if not real.is_relative_to(real_root):
        raise error(f"{where}: {path} is a link that leads outside the session ({real})",
                    hint="remove the link, or copy the file into the session")
    return path
