"""Build cyclonedds ``IdlStruct`` classes from parsed ``.msg`` specs.

Python representation of the fields:

- ``bool`` -> bool; ``byte``, ``char``, ``intN``, ``uintN`` -> int; ``float32``, ``float64`` -> float;
  ``string``, ``string<=N`` -> str.
- nested message -> instance of the nested class.
- ``T[N]`` -> list of N elements; ``T[]``/``T[<=N]`` -> list.
- arrays and sequences of ``uint8``/``byte``/``char`` -> ``bytes`` (much faster than a list of ints for point
  clouds). The annotation stays ``sequence[uint8]`` / ``array[uint8, N]`` so that cyclonedds builds the right
  XTypes type object (it cannot build one for a plain ``bytes`` member, and a Topic needs it); our codec
  (``_cdr``) reads and writes ``bytes``. Lists of ints are accepted when encoding.

Every class is ``@final`` (XCDR1 by default, no DHEADER) and carries ``__ros_spec__`` (the parsed spec),
``__ros_name__`` (``pkg/Type``) and ``__ros_constants__`` (dict); each constant is also a class attribute.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from cyclonedds.idl import IdlMeta, IdlStruct
from cyclonedds.idl import types as t

from ._parse import Field, FieldType, MsgSpec, dependency_order

_PRIMITIVE_ANNOTATIONS: dict[str, Any] = {
    "bool": bool,
    "byte": t.byte,
    "char": t.uint8,  # ROS 2 maps char to uint8
    "int8": t.int8,
    "uint8": t.uint8,
    "int16": t.int16,
    "uint16": t.uint16,
    "int32": t.int32,
    "uint32": t.uint32,
    "int64": t.int64,
    "uint64": t.uint64,
    "float32": t.float32,
    "float64": t.float64,
}


def zero_value(base: str) -> Any:
    """The ROS default of a primitive or string with no explicit default."""
    if base == "bool":
        return False
    if base == "string":
        return ""
    if base in ("float32", "float64"):
        return 0.0
    return 0


def _element_annotation(ftype: FieldType, classes: dict[str, type]) -> Any:
    if ftype.is_primitive:
        return _PRIMITIVE_ANNOTATIONS[ftype.base]
    if ftype.is_string:
        return str if ftype.string_bound is None else t.bounded_str[ftype.string_bound]
    return classes[ftype.base]


def _annotation(ftype: FieldType, classes: dict[str, type]) -> Any:
    elem = _element_annotation(ftype, classes)
    if ftype.array is None:
        return elem
    if ftype.array == "fixed":
        return t.array[elem, ftype.length]
    return t.sequence[elem] if ftype.length is None else t.sequence[elem, ftype.length]


def _scalar_default(base: str, value: Any) -> Any:
    if value is None:
        return zero_value(base)
    if base in ("float32", "float64"):
        return float(value)
    return value


def _dataclass_field(f: Field, classes: dict[str, type]) -> Any:
    ft = f.type
    if ft.array is None:
        if ft.is_nested:
            return dataclasses.field(default_factory=classes[ft.base])
        return dataclasses.field(default=_scalar_default(ft.base, f.default))
    if ft.is_byte_like:
        if f.default is not None:
            data = bytes(f.default)
        else:
            data = bytes(ft.length if ft.array == "fixed" else 0)
        return dataclasses.field(default=data)
    if ft.is_nested:
        cls = classes[ft.base]
        n = ft.length if ft.array == "fixed" else 0
        return dataclasses.field(default_factory=lambda: [cls() for _ in range(n)])
    if f.default is not None:
        values = [_scalar_default(ft.base, v) for v in f.default]
    elif ft.array == "fixed":
        values = [zero_value(ft.base)] * ft.length
    else:
        values = []
    return dataclasses.field(default_factory=lambda: list(values))


def build_class(spec: MsgSpec, classes: dict[str, type]) -> type:
    """One IdlStruct dataclass for ``spec``; nested types must already be in ``classes``."""
    bases = (IdlStruct,)
    namespace = IdlMeta.__prepare__(spec.name, bases, typename=spec.dds_name)
    try:
        for f in spec.fields:
            namespace["__annotations__"][f.name] = _annotation(f.type, classes)
            namespace[f.name] = _dataclass_field(f, classes)
        namespace["__idl_annotations__"]["extensibility"] = "final"
        for c in spec.constants:
            namespace[c.name] = c.value
        namespace["__module__"] = __package__
        namespace["__qualname__"] = spec.name
        namespace["__doc__"] = (
            f"ROS 2 message {spec.package}/msg/{spec.name} (DDS type {spec.dds_name}).\n\n" + (spec.text)
        )
        namespace["__ros_spec__"] = spec
        namespace["__ros_name__"] = spec.full_name
        namespace["__ros_constants__"] = {c.name: c.value for c in spec.constants}
        cls = IdlMeta(spec.name, bases, namespace)
    except BaseException:
        # IdlMeta.__prepare__ pushed a namespace scope that IdlMeta.__new__ would have popped.
        from cyclonedds.idl._main import IDLNamespaceScope

        if IDLNamespaceScope.current is namespace:
            IDLNamespaceScope.exit()
        raise
    return dataclasses.dataclass(cls)


def build_all(specs: dict[str, MsgSpec]) -> dict[str, type]:
    """Classes of every spec, keyed by ``pkg/Type``, in dependency order."""
    classes: dict[str, type] = {}
    for name in dependency_order(specs):
        classes[name] = build_class(specs[name], classes)
    return classes
