"""Serialize many ROS messages of one fixed shape at once, from numpy columns.

A bag of a 10-minute session holds hundreds of thousands of JointState, Float64MultiArray
and TFMessage messages that differ only in a few numbers (stamps, joint values): same
strings, same array lengths, so the same byte layout. Serializing each through the typestore
costs 10-20 µs; here the typestore serializes one *template* message, and the varying
fields are written into a (count, size) byte array with numpy.

Where each field lives in the bytes is asked of the typestore's own serializer, not derived
from the CDR / ROS 1 layout rules: the template is serialized twice, with two different
sentinel values at the field, and the bytes that differ are the field's slot. So alignment
and packing are never re-implemented here, and a layout the library would write differently
cannot slip through (the slot must be exactly as long as the field's data).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.errors import ExportError

FieldPath = tuple[str | int, ...]
Serializer = Callable[[Any], bytes]
U8 = NDArray[np.uint8]

# Two sentinels whose every byte differs, per primitive kind (little-endian, as both
# ROS 1 and ROS 2 CDR as written here).
_SENTINEL_BYTES = (0x11, 0x22)


def _sentinel(dtype: np.dtype[Any], which: int) -> Any:
    raw = bytes([_SENTINEL_BYTES[which]]) * dtype.itemsize
    return np.frombuffer(raw, dtype=dtype)[0]


def _leaf_dtype(value: Any) -> np.dtype[Any] | None:
    """The numpy dtype of a primitive leaf (numbers only; strings and bools are constant)."""
    if isinstance(value, np.ndarray):
        return value.dtype if value.dtype.kind in "iuf" else None
    if isinstance(value, bool):
        return None
    if isinstance(value, float):
        return np.dtype("<f8")
    return None


def _fill(value: Any, which: int, dtypes: dict[str, np.dtype[Any]], name: str) -> Any:
    """``value`` with every numeric leaf set to sentinel ``which`` (copies, never mutates)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        changes = {f.name: _fill(getattr(value, f.name), which, dtypes, f.name)
                   for f in dataclasses.fields(value)}
        return dataclasses.replace(value, **changes)
    if isinstance(value, list):
        return [_fill(v, which, dtypes, name) for v in value]
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf":
            return np.full_like(value, _sentinel(value.dtype, which))
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        dt = dtypes.get(name)
        if dt is None:
            raise ExportError(f"columnar field {name!r}: integer field with unknown width")
        return int(_sentinel(dt, which))
    if isinstance(value, float):
        return float(_sentinel(np.dtype("<f8"), which))
    return value


def _replace_at(msg: Any, path: FieldPath, fn: Callable[[Any], Any]) -> Any:
    if not path:
        return fn(msg)
    head, rest = path[0], path[1:]
    if isinstance(head, int):
        items = list(msg)
        items[head] = _replace_at(items[head], rest, fn)
        return items
    return dataclasses.replace(msg, **{head: _replace_at(getattr(msg, head), rest, fn)})


def _get_at(msg: Any, path: FieldPath) -> Any:
    for part in path:
        msg = msg[part] if isinstance(part, int) else getattr(msg, part)
    return msg


def _numeric_leaves(value: Any) -> tuple[int, np.dtype[Any] | None]:
    """Count of numeric values under ``value`` and their common dtype (None if mixed)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        parts = [_numeric_leaves(getattr(value, f.name)) for f in dataclasses.fields(value)]
    elif isinstance(value, list):
        parts = [_numeric_leaves(v) for v in value]
    else:
        dt = _leaf_dtype(value)
        if dt is None:
            return 0, None
        return (int(value.size) if isinstance(value, np.ndarray) else 1), dt
    count = sum(p[0] for p in parts)
    kinds = {p[1] for p in parts if p[0]}
    return count, (kinds.pop() if len(kinds) == 1 else None)


@dataclass(frozen=True)
class Slot:
    """Where a field's numbers sit in a serialized message: ``count`` values of ``dtype``."""

    path: FieldPath
    offset: int
    dtype: np.dtype[Any]
    count: int


class ColumnPacker:
    """Serialize messages that share ``template``'s shape, varying only the given fields.

    ``int_widths`` names the width of integer fields by field name (rosbags messages hold
    plain Python ints), e.g. ``{"sec": "<i4", "nanosec": "<u4"}``.
    """

    def __init__(self, serialize: Serializer, template: Any, paths: Sequence[FieldPath],
                 int_widths: dict[str, str]) -> None:
        self._widths = {k: np.dtype(v) for k, v in int_widths.items()}
        self.base: U8 = np.frombuffer(serialize(template), np.uint8).copy()
        self.slots = tuple(self._discover(serialize, template, p) for p in paths)

    @property
    def size(self) -> int:
        return int(self.base.size)

    def _discover(self, serialize: Serializer, template: Any, path: FieldPath) -> Slot:
        target = _get_at(template, path)
        if isinstance(target, int) and not isinstance(target, bool):
            name = str(path[-1])
            if name not in self._widths:
                raise ExportError(f"columnar field {'.'.join(map(str, path))}: "
                                  "integer field with unknown width")
            count, dtype = 1, self._widths[name]
        else:
            count, leaf = _numeric_leaves(target)
            if count == 0 or leaf is None:
                raise ExportError(f"columnar field {'.'.join(map(str, path))}: not a block "
                                  "of numbers of one type")
            dtype = leaf
        name = str(path[-1])

        def filled(which: int) -> U8:
            def fill(value: Any) -> Any:
                return _fill(value, which, self._widths, name)

            data = serialize(_replace_at(copy.deepcopy(template), path, fill))
            return np.frombuffer(data, np.uint8)

        a, b = filled(0), filled(1)
        if a.size != self.base.size or b.size != self.base.size:
            raise ExportError(f"columnar field {'.'.join(map(str, path))}: changes the "
                              "message size")
        diff = np.flatnonzero(a != b)
        nbytes = count * dtype.itemsize
        if diff.size != nbytes or diff[-1] - diff[0] + 1 != nbytes:
            raise ExportError(f"columnar field {'.'.join(map(str, path))}: its values are "
                              "not contiguous in the serialized message")
        return Slot(path, int(diff[0]), dtype.newbyteorder("<"), count)

    def pack(self, columns: Sequence[NDArray[Any]]) -> U8:
        """(M, size) bytes: one message per row; ``columns[k]`` is (M, ...) for slot k."""
        if len(columns) != len(self.slots):
            raise ExportError(f"columnar pack: {len(self.slots)} columns expected, "
                              f"got {len(columns)}")
        m = int(np.asarray(columns[0]).shape[0]) if columns else 0
        out = np.empty((m, self.size), np.uint8)
        out[:] = self.base
        for slot, col in zip(self.slots, columns, strict=True):
            values = np.ascontiguousarray(np.asarray(col).reshape(m, slot.count),
                                          dtype=slot.dtype)
            out[:, slot.offset:slot.offset + slot.count * slot.dtype.itemsize] = (
                values.view(np.uint8).reshape(m, -1))
        return out


def rows_to_bytes(rows: U8) -> list[bytes]:
    """Split a (M, size) array of messages into M ``bytes`` objects."""
    flat = rows.tobytes()
    size = rows.shape[1] if rows.ndim == 2 else 0
    return [flat[i:i + size] for i in range(0, len(flat), size)] if size else []
