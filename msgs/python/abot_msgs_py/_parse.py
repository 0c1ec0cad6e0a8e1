"""Parser for ROS 2 ``.msg`` files (the subset of the rosidl syntax the project uses).

Supported: primitive types, nested types with or without a package prefix (``Point`` inside
geometry_msgs means ``geometry_msgs/Point``; ``pkg/msg/Type`` is accepted too), fixed arrays ``T[N]``,
unbounded sequences ``T[]``, bounded sequences ``T[<=N]``, bounded strings ``string<=N``, constants
``uint8 NAME=1``, field defaults ``float64 w 1`` / ``float64[3] v [1, 2, 3]`` and ``#`` comments.
``Header`` is not special: write ``std_msgs/Header``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# ROS primitive -> (struct code, size). `char` is uint8 and `byte` is octet in ROS 2.
PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("B", 1),
    "char": ("B", 1),
    "int8": ("b", 1),
    "uint8": ("B", 1),
    "int16": ("h", 2),
    "uint16": ("H", 2),
    "int32": ("i", 4),
    "uint32": ("I", 4),
    "int64": ("q", 8),
    "uint64": ("Q", 8),
    "float32": ("f", 4),
    "float64": ("d", 8),
}
INT_RANGES: dict[str, tuple[int, int]] = {
    "byte": (0, 0xFF),
    "char": (0, 0xFF),
    "int8": (-(2**7), 2**7 - 1),
    "uint8": (0, 2**8 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1),
    "uint64": (0, 2**64 - 1),
}
FLOATS = ("float32", "float64")
# Element types whose arrays/sequences are represented as Python `bytes`.
BYTE_LIKE = ("uint8", "byte", "char")

_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_FIELD_NAME_RE = re.compile(r"[a-z][a-z0-9_]*")
_CONST_NAME_RE = re.compile(r"[A-Z][A-Z0-9_]*")
_TYPE_RE = re.compile(
    r"(?P<base>[A-Za-z][A-Za-z0-9_]*(?:/(?:msg/)?[A-Za-z][A-Za-z0-9_]*)?)"
    r"(?:<=(?P<sbound>[0-9]+))?"
    r"(?:\[(?P<arr><=)?(?P<alen>[0-9]*)\])?"
)
_LINE_RE = re.compile(r"(?P<type>\S+)\s+(?P<name>[A-Za-z][A-Za-z0-9_]*)\s*(?P<eq>=)?\s*(?P<rest>.*)")


class MsgParseError(ValueError):
    """A `.msg` file that does not follow the supported syntax."""


@dataclass(frozen=True)
class FieldType:
    """The type of one field: a primitive, ``string`` or a nested ``pkg/Type``, maybe in an array."""

    base: str  # primitive name, "string", or resolved "pkg/Type"
    string_bound: int | None = None  # N of string<=N
    array: str | None = None  # None, "fixed" (T[N]), "sequence" (T[] and T[<=N])
    length: int | None = None  # N of T[N], or the bound of T[<=N] (None for T[])

    @property
    def is_primitive(self) -> bool:
        return self.base in PRIMITIVES

    @property
    def is_string(self) -> bool:
        return self.base == "string"

    @property
    def is_nested(self) -> bool:
        return not (self.is_primitive or self.is_string)

    @property
    def is_byte_like(self) -> bool:
        return self.base in BYTE_LIKE

    def element(self) -> FieldType:
        """The type of one element (self when not an array)."""
        return FieldType(self.base, self.string_bound)

    def __str__(self) -> str:
        s = self.base
        if self.string_bound is not None:
            s += f"<={self.string_bound}"
        if self.array == "fixed":
            s += f"[{self.length}]"
        elif self.array == "sequence":
            s += f"[<={self.length}]" if self.length is not None else "[]"
        return s


@dataclass(frozen=True)
class Field:
    name: str
    type: FieldType
    default: Any = None  # parsed default from the .msg, or None


@dataclass(frozen=True)
class Constant:
    name: str
    type: str  # primitive name or "string"
    value: Any


@dataclass
class MsgSpec:
    package: str
    name: str
    fields: list[Field] = field(default_factory=list)
    constants: list[Constant] = field(default_factory=list)
    path: Path | None = None
    text: str = ""

    @property
    def full_name(self) -> str:
        """``pkg/Type``."""
        return f"{self.package}/{self.name}"

    @property
    def dds_name(self) -> str:
        """``pkg::msg::dds_::Type_``, the type name ROS 2 uses on the wire."""
        return f"{self.package}::msg::dds_::{self.name}_"

    def dependencies(self) -> set[str]:
        return {f.type.base for f in self.fields if f.type.is_nested}


def _strip_comment(line: str) -> str:
    """Remove a trailing ``#`` comment, keeping ``#`` inside quotes."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == "\\":
                continue
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


def _parse_type(token: str, package: str) -> FieldType:
    m = _TYPE_RE.fullmatch(token)
    if not m:
        raise MsgParseError(f"invalid type {token!r}")
    base = m.group("base")
    sbound = m.group("sbound")
    if sbound is not None and base != "string":
        raise MsgParseError(f"only string takes a <=N bound, not {base!r}")
    if base not in PRIMITIVES and base != "string":
        if "/" in base:
            parts = base.split("/")
            base = f"{parts[0]}/{parts[-1]}"
        else:
            base = f"{package}/{base}"
    array = length = None
    alen = m.group("alen")  # None without brackets, "" for T[]
    if alen is not None:
        if m.group("arr"):
            if alen == "":
                raise MsgParseError(f"bounded sequence without a bound in {token!r}")
            array, length = "sequence", int(alen)
        elif alen == "":
            array = "sequence"
        else:
            array, length = "fixed", int(alen)
            if length == 0:
                raise MsgParseError(f"fixed array of length 0 in {token!r}")
    return FieldType(base, int(sbound) if sbound is not None else None, array, length)


def _unquote(text: str) -> str:
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        q = text[0]
        body = text[1:-1]
        return body.replace("\\" + q, q).replace("\\\\", "\\")
    return text


def _split_list(inner: str) -> list[str]:
    """Split the inside of ``[a, "b,c", d]`` on commas outside quotes."""
    items: list[str] = []
    cur: list[str] = []
    quote = None
    escaped = False
    for ch in inner:
        if quote:
            cur.append(ch)
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
            cur.append(ch)
        elif ch == ",":
            items.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    if quote:
        raise MsgParseError(f"unterminated quote in [{inner}]")
    last = "".join(cur).strip()
    if last or items:
        items.append(last)
    if any(i == "" for i in items):
        raise MsgParseError(f"empty element in [{inner}]")
    return items


def parse_scalar(base: str, text: str, string_bound: int | None = None) -> Any:
    """Parse one primitive or string literal as the .msg syntax writes it."""
    text = text.strip()
    if base == "string":
        value = _unquote(text)
        if string_bound is not None and len(value.encode()) > string_bound:
            raise MsgParseError(f"string default {value!r} longer than its bound {string_bound}")
        return value
    if base == "bool":
        low = text.lower()
        if low in ("true", "1"):
            return True
        if low in ("false", "0"):
            return False
        raise MsgParseError(f"invalid bool literal {text!r}")
    if base in FLOATS:
        try:
            value = float(text)
        except ValueError:
            raise MsgParseError(f"invalid {base} literal {text!r}") from None
        if base == "float32" and math.isfinite(value) and abs(value) > 3.4028234663852886e38:
            raise MsgParseError(f"{text!r} out of range for float32")
        return value
    try:
        value = int(text, 0)
    except ValueError:
        raise MsgParseError(f"invalid {base} literal {text!r}") from None
    lo, hi = INT_RANGES[base]
    if not lo <= value <= hi:
        raise MsgParseError(f"{value} out of range [{lo}, {hi}] for {base}")
    return value


def _parse_default(ftype: FieldType, text: str) -> Any:
    if ftype.is_nested:
        raise MsgParseError(f"nested type {ftype.base} cannot have a default value")
    if ftype.array is None:
        return parse_scalar(ftype.base, text, ftype.string_bound)
    text = text.strip()
    if not (text.startswith("[") and text.endswith("]")):
        raise MsgParseError(f"array default must be written [a, b, ...], got {text!r}")
    values = [parse_scalar(ftype.base, item, ftype.string_bound) for item in _split_list(text[1:-1])]
    if ftype.array == "fixed" and len(values) != ftype.length:
        raise MsgParseError(f"default has {len(values)} elements, {ftype} needs {ftype.length}")
    if ftype.array == "sequence" and ftype.length is not None and len(values) > ftype.length:
        raise MsgParseError(f"default has {len(values)} elements, more than the bound of {ftype}")
    return values


def parse_msg(package: str, name: str, text: str, path: Path | None = None) -> MsgSpec:
    """Parse the text of one .msg file of ``package`` describing type ``name``."""
    if not _NAME_RE.fullmatch(package) or not _NAME_RE.fullmatch(name):
        raise MsgParseError(f"invalid package or type name {package}/{name}")
    spec = MsgSpec(package=package, name=name, path=path, text=text)
    names: set[str] = set()
    where = str(path) if path else f"{package}/{name}"
    for lineno, raw in enumerate(text.splitlines(), 1):
        try:
            # '#' starts a comment except inside a quoted string default or constant.
            line = _strip_comment(raw).strip()
            if not line:
                continue
            m = _LINE_RE.fullmatch(line)
            if not m:
                raise MsgParseError(f"cannot parse {raw.strip()!r}")
            ftype = _parse_type(m.group("type"), package)
            fname, rest = m.group("name"), m.group("rest").strip()
            if fname in names:
                raise MsgParseError(f"duplicate name {fname!r}")
            names.add(fname)
            if m.group("eq"):
                if ftype.array is not None or not (ftype.is_primitive or ftype.is_string):
                    raise MsgParseError(f"constant {fname} must have a primitive or string type")
                if not _CONST_NAME_RE.fullmatch(fname):
                    raise MsgParseError(f"constant name {fname!r} must be UPPER_CASE")
                if rest == "":
                    raise MsgParseError(f"constant {fname} has no value")
                value = parse_scalar(ftype.base, rest, ftype.string_bound)
                spec.constants.append(Constant(fname, ftype.base, value))
            else:
                if not _FIELD_NAME_RE.fullmatch(fname) or "__" in fname or fname.endswith("_"):
                    raise MsgParseError(f"field name {fname!r} must be lower_snake_case")
                default = _parse_default(ftype, rest) if rest else None
                spec.fields.append(Field(fname, ftype, default))
        except MsgParseError as e:
            raise MsgParseError(f"{where}:{lineno}: {e}") from None
    if not spec.fields:
        # rosidl gives an empty message one dummy member so that it has a wire representation.
        spec.fields.append(Field("structure_needs_at_least_one_member", FieldType("uint8")))
    return spec


_SKIP_DIRS = {"python", "rust", "target", "__pycache__", "node_modules"}


def find_msg_files(root: Path) -> list[tuple[str, Path]]:
    """Every ``<package>/msg/<Type>.msg`` below ``root`` as (package, path), sorted."""
    found: list[tuple[str, Path]] = []
    for path in sorted(root.rglob("*.msg")):
        rel = path.relative_to(root).parts
        if any(p in _SKIP_DIRS or p.startswith(".") for p in rel[:-1]):
            continue
        if path.parent.name != "msg" or len(path.parts) < 3:
            continue
        found.append((path.parent.parent.name, path))
    return found


def load_specs(root: Path) -> dict[str, MsgSpec]:
    """Parse every .msg file below ``root``; returns ``pkg/Type`` -> spec. Checks references."""
    specs: dict[str, MsgSpec] = {}
    for package, path in find_msg_files(root):
        spec = parse_msg(package, path.stem, path.read_text(encoding="utf-8"), path)
        if spec.full_name in specs:
            raise MsgParseError(f"{spec.full_name} defined twice: {specs[spec.full_name].path} and {path}")
        specs[spec.full_name] = spec
    for spec in specs.values():
        for f in spec.fields:
            if f.type.is_nested and f.type.base not in specs:
                raise MsgParseError(f"{spec.path}: field {f.name} refers to unknown type {f.type.base}")
    return specs


def dependency_order(specs: dict[str, MsgSpec]) -> list[str]:
    """Type names ordered so that every type comes after the types it contains."""
    order: list[str] = []
    state: dict[str, int] = {}  # 1 = visiting, 2 = done

    def visit(name: str, chain: tuple[str, ...]) -> None:
        s = state.get(name)
        if s == 2:
            return
        if s == 1:
            raise MsgParseError(f"recursive message definition: {' -> '.join((*chain, name))}")
        state[name] = 1
        for dep in sorted(specs[name].dependencies()):
            visit(dep, (*chain, name))
        state[name] = 2
        order.append(name)

    for name in sorted(specs):
        visit(name, ())
    return order
