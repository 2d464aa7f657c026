"""Importers for headset recordings, in one explicit registry.

Each importer is a module here exposing ``IMPORTER`` (:class:`~.base.Importer`). Detection
asks the importers, in the registry's order (specific before generic), whether a file's
first bytes look like theirs; the suffix only breaks ties between sniffers that all agree.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

from hgcli.errors import IngestError
from hgcli.session.formats import (
    device_portal,
    hl2ss,
    mcap_session,
    mesh,
    plain_csv,
    quest_room,
    webxr,
)
from hgcli.session.formats.base import SNIFF_BYTES, Importer

IMPORTERS: Mapping[str, Importer] = MappingProxyType({
    imp.name: imp
    for imp in (
        mcap_session.IMPORTER,
        hl2ss.IMPORTER,
        device_portal.IMPORTER,
        webxr.IMPORTER,
        quest_room.IMPORTER,
        plain_csv.IMPORTER,
        mesh.IMPORTER,
    )
})


def get_importer(name: str) -> Importer:
    """The importer called ``name``, or an IngestError listing the known ones."""
    try:
        return IMPORTERS[name]
    except KeyError:
        raise IngestError(f"unknown format {name!r}",
                          hint=f"known formats: {', '.join(IMPORTERS)}") from None


def detect(path: Path) -> Importer:
    """The importer whose sniffer recognises the file's content."""
    try:
        with path.open("rb") as fh:
            head = fh.read(SNIFF_BYTES)
    except FileNotFoundError:
        raise IngestError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise IngestError(f"{path}: is a folder, not a file") from None
    except OSError as err:
        raise IngestError(f"{path}: cannot be read ({err.strerror or err})") from None
    if not head:
        raise IngestError(f"{path}: the file is empty")
    matches = [imp for imp in IMPORTERS.values() if imp.sniff(head, path)]
    if not matches:
        raise IngestError(f"{path}: format not recognised from its content",
                          hint=f"pass --format (one of {', '.join(IMPORTERS)})")
    by_suffix = [imp for imp in matches if path.suffix.lower() in imp.suffixes]
    return by_suffix[0] if by_suffix else matches[0]


__all__ = ["IMPORTERS", "Importer", "detect", "get_importer"]
