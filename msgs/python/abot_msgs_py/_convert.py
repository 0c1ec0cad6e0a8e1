"""Conversion between message instances and plain JSON-able dicts.

Dicts use the field names of the .msg file; nested messages are dicts, arrays and sequences are lists
(``uint8``/``byte``/``char`` data as a list of ints), e.g. ``builtin_interfaces/Time`` is
``{"sec": 1, "nanosec": 2}``. This is the shape serde_json gives the generated Rust structs.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from ._parse import FLOATS, INT_RANGES, FieldType, MsgSpec

_F32 = struct.Struct("<f")


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain dict of a message instance (recursively)."""
    spec: MsgSpec | None = getattr(type(obj), "__ros_spec__", None)
    if spec is None:
        raise TypeError(f"to_dict() needs a generated message instance, got {type(obj).__name__}")
    return {f.name: _value_to_plain(getattr(obj, f.name), f.type) for f in spec.fields}


def _scalar_to_plain(v: Any, ft: FieldType) -> Any:
    if ft.is_nested:
        return to_dict(v)
    if ft.base in FLOATS:
        return float(v)
    if ft.base == "bool":
        return bool(v)
    return v


def _value_to_plain(v: Any, ft: FieldType) -> Any:
    if ft.array is None:
        return _scalar_to_plain(v, ft)
    if ft.is_byte_like:
        return list(bytes(v))
    elem = ft.element()
    return [_scalar_to_plain(x, elem) for x in v]


def from_dict(cls: type, d: Any, path: str = "") -> Any:
    """Instance of ``cls`` from a plain dict; missing fields take their defaults, unknown keys are errors."""
    spec: MsgSpec = cls.__ros_spec__
    where = path or spec.full_name
    if isinstance(d, cls):
        return d
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected an object for {spec.full_name}, got {type(d).__name__}")
    known = {f.name for f in spec.fields}
    unknown = [k for k in d if k not in known]
    if unknown:
        raise ValueError(
            f"{where}: unknown field(s) {unknown} for {spec.full_name} (fields: {sorted(known)})"
        )
    kwargs = {}
    for f in spec.fields:
        if f.name in d:
            p = f"{path}.{f.name}" if path else f.name
            kwargs[f.name] = _value_from_plain(d[f.name], f.type, p, cls.__ros_registry__)
    return cls(**kwargs)


def _scalar_from_plain(v: Any, ft: FieldType, path: str, classes: dict[str, type]) -> Any:
    base = ft.base
    if ft.is_nested:
        return from_dict(classes[base], v, path)
    if base == "string":
        if not isinstance(v, str):
            raise ValueError(f"{path}: expected a string, got {type(v).__name__}")
        if ft.string_bound is not None and len(v.encode("utf-8")) > ft.string_bound:
            raise ValueError(f"{path}: string exceeds its bound {ft.string_bound}")
        return v
    if base == "bool":
        if not isinstance(v, bool):
            raise ValueError(f"{path}: expected true/false, got {v!r}")
        return v
    if base in FLOATS:
        if v is None:
            # serde_json writes NaN and +-inf as null; NaN is the only faithful guess.
            return math.nan
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ValueError(f"{path}: expected a number for {base}, got {v!r}")
        v = float(v)
        if base == "float32":
            if math.isfinite(v) and abs(v) > 3.4028235677973366e38:
                raise ValueError(f"{path}: {v!r} is out of range for float32")
            v = _F32.unpack(_F32.pack(v))[0]  # the value the float32 on the wire will have
        return v
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"{path}: expected an integer for {base}, got {v!r}")
    lo, hi = INT_RANGES[base]
    if not lo <= v <= hi:
        raise ValueError(f"{path}: {v} is out of range [{lo}, {hi}] for {base}")
    return v


def _value_from_plain(v: Any, ft: FieldType, path: str, classes: dict[str, type]) -> Any:
    if ft.array is None:
        return _scalar_from_plain(v, ft, path, classes)
    if ft.is_byte_like and isinstance(v, bytes | bytearray):
        items: Any = v
    elif isinstance(v, list | tuple):
        items = v
    else:
        raise ValueError(f"{path}: expected a list for {ft}, got {type(v).__name__}")
    n = len(items)
    if ft.array == "fixed" and n != ft.length:
        raise ValueError(f"{path}: {ft} needs exactly {ft.length} elements, got {n}")
    if ft.array == "sequence" and ft.length is not None and n > ft.length:
        raise ValueError(f"{path}: {n} elements exceed the bound of {ft}")
    if ft.is_byte_like:
        if isinstance(items, bytes | bytearray):
            return bytes(items)
        for i, x in enumerate(items):
            if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x <= 255:
                raise ValueError(f"{path}[{i}]: expected an integer 0..255, got {x!r}")
        return bytes(items)
    elem = ft.element()
    return [_scalar_from_plain(x, elem, f"{path}[{i}]", classes) for i, x in enumerate(items)]
