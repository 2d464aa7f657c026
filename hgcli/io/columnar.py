"""Serialize many ROS messages of one fixed shape at once, from numpy columns.

A bag of a 10-minute session holds hundreds of thousands of JointState, Float64MultiArray
and TFMessage messages that differ only in a few numbers (stamps, joint values): same
strings, same array lengths, so the same byte layout. Serializing each through the typestore
costs 10-20 µs; here the typestore serializes one *template* message, and the varying
fields are written into a (count, size) byte array with numpy.

Where each field lives in the bytes is asked of the typestore's own serializer, not derived
from the CDR / ROS 1 layout rules: every varying field of the template is given distinct
random values, the message is serialized once, and each field's slot is where its values'
bytes occur (exactly once). Then the packer must reproduce that serialized message byte for
byte from the same values, or it refuses. So alignment and packing are never re-implemented
here, and a layout the library would write differently cannot slip through.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import U8
from hgcli.errors import ExportError

FieldPath = tuple[str | int, ...]
Serializer = Callable[[Any], bytes]


def _where(path: FieldPath) -> str:
    return ".".join(map(str, path))


def _get_at(msg: Any, path: FieldPath) -> Any:
    for part in path:
        msg = msg[part] if isinstance(part, int) else getattr(msg, part)
    return msg


def _replace_at(msg: Any, path: FieldPath, fn: Callable[[Any], Any]) -> Any:
    """A copy of ``msg`` with the value at ``path`` replaced by ``fn(value)``."""
    if not path:
        return fn(msg)
    head, rest = path[0], path[1:]
    if isinstance(head, int):
        items = list(msg)
        items[head] = _replace_at(items[head], rest, fn)
        return items
    return dataclasses.replace(msg, **{head: _replace_at(getattr(msg, head), rest, fn)})


def _leaves(value: Any, name: str, widths: dict[str, np.dtype[Any]]
            ) -> Iterator[tuple[np.dtype[Any], int]]:
    """The numeric leaves under ``value`` in serialization (field) order: (dtype, count)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            yield from _leaves(getattr(value, f.name), f.name, widths)
    elif isinstance(value, list):
        for v in value:
            yield from _leaves(v, name, widths)
    elif isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf" and value.size:
            yield value.dtype, int(value.size)
    elif isinstance(value, float):
        yield np.dtype("<f8"), 1
    elif isinstance(value, int) and not isinstance(value, bool):
        if name not in widths:
            raise ExportError(f"columnar field {name!r}: integer field with unknown width")
        yield widths[name], 1


def _assign(value: Any, name: str, vals: Iterator[Any],
            widths: dict[str, np.dtype[Any]]) -> Any:
    """A copy of ``value`` with its numeric leaves taken, in order, from ``vals``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.replace(value, **{
            f.name: _assign(getattr(value, f.name), f.name, vals, widths)
            for f in dataclasses.fields(value)})
    if isinstance(value, list):
        return [_assign(v, name, vals, widths) for v in value]
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf" and value.size:
            return np.array([next(vals) for _ in range(value.size)],
                            value.dtype).reshape(value.shape)
        return value
    if isinstance(value, float):
        return float(next(vals))
    if isinstance(value, int) and not isinstance(value, bool):
        return int(next(vals))
    return value


def _probe_values(dtype: np.dtype[Any], count: int, rng: np.random.Generator) -> NDArray[Any]:
    """``count`` random values of ``dtype`` whose bytes are unlikely to occur by chance."""
    if dtype.kind == "f":
        return rng.uniform(1.0, 2.0, count).astype(dtype)  # finite, mantissa bits random
    if dtype.itemsize < 4:
        raise ExportError(f"columnar fields of {dtype.itemsize}-byte integers are not "
                          "supported (their values cannot be told apart)")
    hi = 2**30 if dtype.itemsize == 4 else 2**62
    return rng.integers(2**24, hi, count).astype(dtype)


def _assigner(name: str, vals: NDArray[Any], widths: dict[str, np.dtype[Any]]
              ) -> Callable[[Any], Any]:
    def assign(value: Any) -> Any:
        return _assign(value, name, iter(vals.tolist()), widths)

    return assign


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
        widths = {k: np.dtype(v) for k, v in int_widths.items()}
        self.base: U8 = np.frombuffer(serialize(template), np.uint8).copy()
        rng = np.random.default_rng(0x5EED)
        probe, blocks = template, []
        for path in paths:
            kinds = list(_leaves(_get_at(template, path), str(path[-1]), widths))
            dtypes = {d for d, _ in kinds}
            if not kinds or len(dtypes) != 1:
                raise ExportError(f"columnar field {_where(path)}: not a block of numbers "
                                  "of one type")
            dtype = dtypes.pop().newbyteorder("<")
            vals = _probe_values(dtype, sum(c for _, c in kinds), rng)
            probe = _replace_at(probe, path, _assigner(str(path[-1]), vals, widths))
            blocks.append((path, dtype, vals))
        data = serialize(probe)
        if len(data) != self.base.size:
            raise ExportError("columnar fields change the message size")
        slots = []
        for path, dtype, vals in blocks:
            pattern = vals.tobytes()
            at = data.find(pattern)
            if at < 0 or data.find(pattern, at + 1) >= 0:
                raise ExportError(f"columnar field {_where(path)}: its values are not one "
                                  "contiguous block in the serialized message")
            slots.append(Slot(path, at, dtype, len(vals)))
        self.slots = tuple(slots)
        again = self.pack([vals[None, :] for _, _, vals in blocks])
        if again.tobytes() != data:
            raise ExportError("columnar serialization differs from the typestore's; "
                              "refusing to write")

    @property
    def size(self) -> int:
        return int(self.base.size)

    def pack(self, columns: Sequence[NDArray[Any]]) -> U8:
        """(M, size) bytes: one message per row; ``columns[k]`` is (M, ...) for slot k."""
        if len(columns) != len(self.slots):
            raise ExportError(f"columnar pack: {len(self.slots)} columns expected, "
                              f"got {len(columns)}")
        m = int(np.asarray(columns[0]).shape[0]) if columns else 0
        out = np.empty((m, self.size), np.uint8)
        out[:] = self.base
        for slot, col in zip(self.slots, columns, strict=True):
            raw = np.asarray(col).reshape(m, slot.count)
            if slot.dtype.kind in "iu" and raw.size:
                info = np.iinfo(slot.dtype)
                if raw.min() < info.min or raw.max() > info.max:
                    raise ExportError(f"columnar field {_where(slot.path)}: a value does not "
                                      f"fit in {slot.dtype.name} ({raw.min()} … {raw.max()})")
            values = np.ascontiguousarray(raw, dtype=slot.dtype)
            out[:, slot.offset:slot.offset + slot.count * slot.dtype.itemsize] = (
                values.view(np.uint8).reshape(m, -1))
        return out


def rows_to_bytes(rows: U8) -> list[bytes]:
    """Split a (M, size) array of messages into M ``bytes`` objects."""
    flat = rows.tobytes()
    size = rows.shape[1] if rows.ndim == 2 else 0
    return [flat[i:i + size] for i in range(0, len(flat), size)] if size else []
