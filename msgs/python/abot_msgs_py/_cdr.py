"""CDR (XCDR1) encoding and strict decoding of the generated message classes.

The payload format is the one of a DDS sample and of a rosbag2 MCAP record: a 4-byte encapsulation
header (2-byte big-endian representation id, 2-byte options) followed by the plain CDR body. ROS 2 uses
``CDR_LE`` (id 0x0001), i.e. header ``00 01 00 00``. Alignment is natural (1, 2, 4 or 8 bytes; float64 and
int64 align to 8) and counted from the start of the body, after the header; structs add no alignment or
padding of their own; a sequence is a uint32 count followed by its elements; a string is a uint32 length
that counts the terminating NUL, the UTF-8 bytes and the NUL.

What cyclonedds 11.0.1 (PyPI) does, as measured (tests/python/test_msgs.py checks the first two):

- ``IDL.serialize()`` uses XCDR2 only if the type "defaults to XCDR2", which it does when the type or a
  nested type is ``@appendable``/``@mutable`` or has ``Optional`` members. Our classes are all ``@final``
  with plain members, so the default is XCDR1 (header 00 01 00 00); XCDR2 (00 07 00 00) would cap the
  alignment at 4 and move every float64 that follows an odd number of 4-byte words.
- ``serialize()`` does not pad: the payload ends with the last byte of the body and the options bytes are
  00 00. std_msgs/Bool is ``00 01 00 00 01`` (5 bytes), LowState 553 bytes. That is exactly what RustDDS'
  ``cdr_encoding::to_vec`` produces (header 00 01 00 00 + body, no trailing padding).
- On the wire (sniffed on ``lo`` between two processes) the C core pads the serialized payload with zero
  bytes to a multiple of 4 but leaves the options at 00 00, i.e. it does NOT record the padding count in
  the options' low 2 bits: Bool arrives as ``00 01 00 00 01 00 00 00`` (8 bytes), std_msgs/String "ab" as
  12 bytes instead of 11, LowState as 556 instead of 553. A reader therefore has to accept up to 3 trailing
  bytes; ``decode`` does, and rejects more than that.
- cyclonedds' own ``deserialize()`` is lenient: a truncated string or ``bytes`` member yields a short value
  instead of an error, a string length of 0 reads past its data, a bool byte of 2 reads as True.

So this module has its own encoder and bounds-checked decoder. The encoder's output is byte-identical to
``IDL.serialize(obj, use_version_2=False)`` (the tests compare them on random values of every type) and
about 4x faster (the encoders and decoders pack runs of consecutive primitive fields, flattened through
nested structs, with one precompiled ``struct.Struct``). The generated classes route ``serialize()`` and
``deserialize()`` (what cyclonedds' DataWriter / DataReader call) here for XCDR1 little-endian data, so a
malformed DDS sample makes ``DataReader.take()`` raise ValueError instead of returning garbage.

``decode`` accepts CDR_LE and CDR_BE (the two plain XCDR1 encodings); anything else (PL_CDR, XCDR2, ...)
is rejected. Trailing bytes are allowed only as up to 3 bytes of padding; when the options' low 2 bits are
set they say how many bytes at the end are padding and those are excluded first.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from operator import attrgetter
from typing import Any

from ._parse import PRIMITIVES, FieldType, MsgSpec

_ORIGIN = 4  # alignment is counted from the end of the encapsulation header
_ZEROS = [b"\0" * i for i in range(8)]

ENCAPSULATIONS = {
    0x0000: "CDR_BE",
    0x0001: "CDR_LE",
    0x0002: "PL_CDR_BE",
    0x0003: "PL_CDR_LE",
    0x0006: "CDR2_BE",
    0x0007: "CDR2_LE",
    0x0008: "D_CDR2_BE",
    0x0009: "D_CDR2_LE",
    0x000A: "PL_CDR2_BE",
    0x000B: "PL_CDR2_LE",
}
HEADER_CDR_LE = b"\x00\x01\x00\x00"


class _Malformed(Exception):
    def __init__(self, message: str, offset: int) -> None:
        super().__init__(message)
        self.message = message
        self.offset = offset
        self.path: list[str] = []  # innermost first


Decoder = Callable[[bytes, int, int], tuple[Any, int]]
Encoder = Callable[[Any, bytearray], None]
Op = Callable[[bytes, int, int, dict], int]  # struct-level decode step: fills the kwargs dict


def _truncated(what: str, need: int, pos: int, end: int) -> _Malformed:
    return _Malformed(f"truncated: {what} needs {need} bytes, {max(0, end - pos)} left", pos)


def _spec(cls: type) -> MsgSpec:
    return cls.__ros_spec__


def _run_structs(endian: str, codes: list[tuple[str, int]]) -> tuple[int, list[struct.Struct]]:
    """For a run of primitives: its largest alignment A and one Struct per start phase (offset mod A),
    with the alignment padding between (and before) the members written as pad bytes."""
    max_align = max(size for _, size in codes)
    structs = []
    for phase in range(max_align):
        pos = phase
        fmt = [endian]
        for code, size in codes:
            pad = (-pos) % size
            if pad:
                fmt.append(f"{pad}x")
            fmt.append(code)
            pos += pad + size
        structs.append(struct.Struct("".join(fmt)))
    return max_align, structs


class _Flat:
    """A struct made only of non-bool primitives and nested such structs: its leaves in wire order and
    a builder that makes the instance from a flat tuple of leaf values."""

    def __init__(self, cls: type, classes: dict[str, type]) -> None:
        self.cls = cls
        self.leaves: list[tuple[str, str]] = []  # (dotted path, primitive)
        parts: list[tuple[int, Any]] = []  # (number of leaves, nested _Flat or None)
        for f in _spec(cls).fields:
            if f.type.is_primitive:
                self.leaves.append((f.name, f.type.base))
                parts.append((1, None))
            else:
                sub = _flat(classes[f.type.base], classes)
                self.leaves.extend((f"{f.name}.{p}", b) for p, b in sub.leaves)
                parts.append((len(sub.leaves), sub))
        self.n = len(self.leaves)
        if all(sub is None for _, sub in parts):
            n = self.n
            self.build = lambda vals, i: cls(*vals[i : i + n])
        else:

            def build(vals: tuple, i: int) -> Any:
                args = []
                for count, sub in parts:
                    args.append(vals[i] if sub is None else sub.build(vals, i))
                    i += count
                return cls(*args)

            self.build = build
        names = [p for p, _ in self.leaves]
        getter = attrgetter(*names)
        self.get = getter if len(names) > 1 else (lambda o: (getter(o),))


def _is_flat(cls: type, classes: dict[str, type]) -> bool:
    for f in _spec(cls).fields:
        ft = f.type
        if ft.array is not None or ft.is_string or ft.base == "bool":
            return False
        if ft.is_nested and not _is_flat(classes[ft.base], classes):
            return False
    return True


_FLAT_CACHE: dict[int, _Flat | None] = {}


def _flat(cls: type, classes: dict[str, type]) -> _Flat | None:
    key = id(cls)
    if key not in _FLAT_CACHE:
        _FLAT_CACHE[key] = _Flat(cls, classes) if _is_flat(cls, classes) else None
    return _FLAT_CACHE[key]


def _run_items(spec: MsgSpec, classes: dict[str, type]) -> list[Any]:
    """Fields grouped as: ("run", [(field, leaves, flat or None)]) for consecutive primitives / flat structs,
    ("field", field) for everything else."""
    items: list[Any] = []
    run: list[Any] = []
    for f in spec.fields:
        ft = f.type
        member = None
        if ft.array is None and ft.is_primitive and ft.base != "bool":
            member = (f, [(f.name, ft.base)], None)
        elif ft.array is None and ft.is_nested:
            flat = _flat(classes[ft.base], classes)
            if flat is not None:
                member = (f, [(f"{f.name}.{p}", b) for p, b in flat.leaves], flat)
        if member is not None:
            run.append(member)
            continue
        if run:
            items.append(("run", run))
            run = []
        items.append(("field", f))
    if run:
        items.append(("run", run))
    return items


# ------------------------------------------------------------------------------------------ decoder
class _Decoders:
    """Builds (and caches) one decoder function per (class, byte order)."""

    def __init__(self, classes: dict[str, type], endian: str) -> None:
        self.classes = classes
        self.e = endian
        self.u32 = struct.Struct(endian + "I")
        self.structs: dict[str, Decoder] = {}
        self.min_sizes: dict[str, int] = {}

    def min_size(self, ft: FieldType) -> int:
        """Lower bound of the encoded size of one value (alignment ignored), used to reject absurd
        sequence counts before looping over them."""
        if ft.array == "fixed":
            return ft.length * self.min_size(ft.element())
        if ft.array == "sequence":
            return 4
        if ft.is_primitive:
            return PRIMITIVES[ft.base][1]
        if ft.is_string:
            return 5
        if ft.base not in self.min_sizes:
            spec = _spec(self.classes[ft.base])
            self.min_sizes[ft.base] = max(1, sum(self.min_size(f.type) for f in spec.fields))
        return self.min_sizes[ft.base]

    def struct_decoder(self, name: str) -> Decoder:
        dec = self.structs.get(name)
        if dec is not None:
            return dec
        cls = self.classes[name]
        ops: list[Op] = []
        for kind, item in _run_items(_spec(cls), self.classes):
            ops.append(self.run_op(item) if kind == "run" else self.field_op(item.name, item.type))

        def decode_struct(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
            values: dict[str, Any] = {}
            for op in ops:
                pos = op(buf, pos, end, values)
            return cls(**values), pos

        self.structs[name] = decode_struct
        return decode_struct

    def field_op(self, fname: str, ft: FieldType) -> Op:
        dec = self.field_decoder(ft)

        def op(buf: bytes, pos: int, end: int, values: dict) -> int:
            try:
                values[fname], pos = dec(buf, pos, end)
            except _Malformed as e:
                e.path.append(fname)
                raise
            return pos

        return op

    def run_op(self, members: list[Any]) -> Op:
        codes = [(PRIMITIVES[b][0], PRIMITIVES[b][1]) for _, leaves, _ in members for _, b in leaves]
        max_align, structs = _run_structs(self.e, codes)
        assemble: list[tuple[str, int, Any]] = []  # (field, first leaf index, flat or None)
        i = 0
        for f, leaves, flat in members:
            assemble.append((f.name, i, flat))
            i += len(leaves)
        slow = [self.field_op(f.name, f.type) for f, _, _ in members]

        def op(buf: bytes, pos: int, end: int, values: dict) -> int:
            st = structs[(pos - _ORIGIN) % max_align]
            if pos + st.size > end:
                start = pos
                for s in slow:  # truncated: find the field and produce the precise error
                    pos = s(buf, pos, end, values)
                raise _truncated("fields", st.size, start, end)  # not reached: a slow op raises first
            vals = st.unpack_from(buf, pos)
            for fname, idx, flat in assemble:
                values[fname] = vals[idx] if flat is None else flat.build(vals, idx)
            return pos + st.size

        return op

    def field_decoder(self, ft: FieldType) -> Decoder:
        if ft.array is None:
            return self.element_decoder(ft)
        if ft.is_primitive:
            return self.primitive_array_decoder(ft)
        if ft.array == "fixed" and ft.is_nested:
            flat = _flat(self.classes[ft.base], self.classes)
            if flat is not None:
                return self.flat_array_decoder(ft, flat)
        elem = self.element_decoder(ft.element())
        if ft.array == "fixed":
            n = ft.length

            def decode_array(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
                out = []
                for i in range(n):
                    try:
                        v, pos = elem(buf, pos, end)
                    except _Malformed as e:
                        e.path.append(f"[{i}]")
                        raise
                    out.append(v)
                return out, pos

            return decode_array

        u32 = self.u32
        bound = ft.length
        min_elem = self.min_size(ft.element())

        def decode_sequence(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
            pos += (_ORIGIN - pos) % 4
            if pos + 4 > end:
                raise _truncated("sequence length", 4, pos, end)
            (count,) = u32.unpack_from(buf, pos)
            if bound is not None and count > bound:
                raise _Malformed(f"sequence length {count} exceeds its bound {bound}", pos)
            pos += 4
            if count * min_elem > end - pos:
                raise _Malformed(
                    f"sequence length {count} needs at least {count * min_elem} bytes, "
                    f"{max(0, end - pos)} left",
                    pos - 4,
                )
            out = []
            for i in range(count):
                try:
                    v, pos = elem(buf, pos, end)
                except _Malformed as e:
                    e.path.append(f"[{i}]")
                    raise
                out.append(v)
            return out, pos

        return decode_sequence

    def flat_array_decoder(self, ft: FieldType, flat: _Flat) -> Decoder:
        n, k = ft.length, flat.n
        codes = [(PRIMITIVES[b][0], PRIMITIVES[b][1]) for _ in range(n) for _, b in flat.leaves]
        max_align, structs = _run_structs(self.e, codes)
        build = flat.build
        elem = self.struct_decoder(ft.base)

        def decode_flat_array(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
            st = structs[(pos - _ORIGIN) % max_align]
            if pos + st.size > end:
                for i in range(n):  # truncated: find the element for the error message
                    try:
                        _, pos = elem(buf, pos, end)
                    except _Malformed as e:
                        e.path.append(f"[{i}]")
                        raise
                raise _truncated(f"{n} elements", st.size, pos, end)  # not reached: an element raises first
            vals = st.unpack_from(buf, pos)
            return [build(vals, i * k) for i in range(n)], pos + st.size

        return decode_flat_array

    def element_decoder(self, ft: FieldType) -> Decoder:
        if ft.is_nested:
            inner: list[Decoder] = []

            # Resolved on first use, so the cache handles any definition order.
            def decode_nested(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
                if not inner:
                    inner.append(self.struct_decoder(ft.base))
                return inner[0](buf, pos, end)

            return decode_nested
        if ft.is_string:
            return self.string_decoder(ft.string_bound)
        return self.primitive_decoder(ft.base)

    def primitive_decoder(self, base: str) -> Decoder:
        code, size = PRIMITIVES[base]
        st = struct.Struct(self.e + code)

        if base == "bool":

            def decode_bool(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
                if pos + 1 > end:
                    raise _truncated("bool", 1, pos, end)
                v = buf[pos]
                if v > 1:
                    raise _Malformed(f"invalid bool byte 0x{v:02x}", pos)
                return v == 1, pos + 1

            return decode_bool

        def decode_primitive(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
            pos += (_ORIGIN - pos) % size
            if pos + size > end:
                raise _truncated(base, size, pos, end)
            return st.unpack_from(buf, pos)[0], pos + size

        return decode_primitive

    def string_decoder(self, bound: int | None) -> Decoder:
        u32 = self.u32

        def decode_string(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
            pos += (_ORIGIN - pos) % 4
            if pos + 4 > end:
                raise _truncated("string length", 4, pos, end)
            (n,) = u32.unpack_from(buf, pos)
            if n == 0:
                raise _Malformed("string length 0 (a CDR string length counts its terminating NUL)", pos)
            pos += 4
            if n > end - pos:
                raise _Malformed(f"string length {n} exceeds the {max(0, end - pos)} bytes left", pos - 4)
            if buf[pos + n - 1] != 0:
                raise _Malformed("string is not NUL-terminated", pos + n - 1)
            if bound is not None and n - 1 > bound:
                raise _Malformed(f"string of {n - 1} bytes exceeds its bound {bound}", pos - 4)
            try:
                s = buf[pos : pos + n - 1].decode("utf-8")
            except UnicodeDecodeError as exc:
                raise _Malformed(f"string is not valid UTF-8 ({exc.reason})", pos + exc.start) from None
            return s, pos + n

        return decode_string

    def primitive_array_decoder(self, ft: FieldType) -> Decoder:
        base = ft.base
        code, size = PRIMITIVES[base]
        code = "B" if base == "bool" else code
        e = self.e
        u32 = self.u32
        byte_like = ft.is_byte_like
        is_bool = base == "bool"

        def read_block(buf: bytes, pos: int, end: int, count: int) -> tuple[Any, int]:
            if count and size > 1:
                pos += (_ORIGIN - pos) % size
            nbytes = count * size
            if pos + nbytes > end:
                raise _truncated(f"{count} x {base}", nbytes, pos, end)
            if byte_like:
                return buf[pos : pos + nbytes], pos + nbytes
            values = list(struct.unpack_from(f"{e}{count}{code}", buf, pos))
            if is_bool:
                for i, v in enumerate(values):
                    if v > 1:
                        raise _Malformed(f"invalid bool byte 0x{v:02x} at element {i}", pos + i)
                values = [v == 1 for v in values]
            return values, pos + nbytes

        if ft.array == "fixed":
            n = ft.length

            def decode_fixed(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
                return read_block(buf, pos, end, n)

            return decode_fixed

        bound = ft.length

        def decode_seq(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
            pos += (_ORIGIN - pos) % 4
            if pos + 4 > end:
                raise _truncated("sequence length", 4, pos, end)
            (count,) = u32.unpack_from(buf, pos)
            if bound is not None and count > bound:
                raise _Malformed(f"sequence length {count} exceeds its bound {bound}", pos)
            pos += 4
            if count * size > end - pos:
                raise _Malformed(
                    f"sequence length {count} of {base} needs {count * size} bytes, {max(0, end - pos)} left",
                    pos - 4,
                )
            return read_block(buf, pos, end, count)

        return decode_seq


# ------------------------------------------------------------------------------------------ encoder
class _Encoders:
    """One little-endian XCDR1 encoder function per class: ``enc(obj, out: bytearray)`` appends the body.
    ``len(out)`` is the absolute payload offset (the header is already in ``out``)."""

    def __init__(self, classes: dict[str, type]) -> None:
        self.classes = classes
        self.structs: dict[str, Encoder] = {}
        self.u32 = struct.Struct("<I")

    def struct_encoder(self, name: str) -> Encoder:
        enc = self.structs.get(name)
        if enc is not None:
            return enc
        ops: list[Encoder] = []
        for kind, item in _run_items(_spec(self.classes[name]), self.classes):
            if kind == "run":
                ops.append(self.run_encoder(item))
            else:
                ops.append(self.field_encoder(item.name, item.type))

        if len(ops) == 1:
            enc = ops[0]
        else:

            def enc(obj: Any, out: bytearray) -> None:
                for op in ops:
                    op(obj, out)

        self.structs[name] = enc
        return enc

    def run_encoder(self, members: list[Any]) -> Encoder:
        leaves = [leaf for _, ls, _ in members for leaf in ls]
        codes = [(PRIMITIVES[b][0], PRIMITIVES[b][1]) for _, b in leaves]
        max_align, structs = _run_structs("<", codes)
        names = [p for p, _ in leaves]
        getter = attrgetter(*names)
        if len(names) == 1:
            st0 = structs

            def enc1(obj: Any, out: bytearray) -> None:
                out += st0[(len(out) - _ORIGIN) % max_align].pack(getter(obj))

            return enc1

        def enc(obj: Any, out: bytearray) -> None:
            out += structs[(len(out) - _ORIGIN) % max_align].pack(*getter(obj))

        return enc

    def field_encoder(self, fname: str, ft: FieldType) -> Encoder:
        get = attrgetter(fname)
        if ft.array is None:
            elem = self.element_encoder(ft)
            return lambda obj, out: elem(get(obj), out)
        u32 = self.u32
        if ft.is_byte_like:
            if ft.array == "fixed":
                return lambda obj, out: out.extend(get(obj))

            def enc_bytes(obj: Any, out: bytearray) -> None:
                v = get(obj)
                out += _ZEROS[(_ORIGIN - len(out)) % 4]
                out += u32.pack(len(v))
                out += v if isinstance(v, bytes | bytearray) else bytes(v)

            return enc_bytes
        if ft.is_primitive:
            code, size = PRIMITIVES[ft.base]
            if ft.array == "fixed":
                n = ft.length
                max_align, structs = _run_structs("<", [(code, size)] * n)

                def enc_fixed(obj: Any, out: bytearray) -> None:
                    out += structs[(len(out) - _ORIGIN) % max_align].pack(*get(obj))

                return enc_fixed

            def enc_prim_seq(obj: Any, out: bytearray) -> None:
                v = get(obj)
                out += _ZEROS[(_ORIGIN - len(out)) % 4]
                out += u32.pack(len(v))
                if v:
                    out += _ZEROS[(_ORIGIN - len(out)) % size]
                    out += struct.pack(f"<{len(v)}{code}", *v)

            return enc_prim_seq
        if ft.array == "fixed" and ft.is_nested:
            flat = _flat(self.classes[ft.base], self.classes)
            if flat is not None:
                codes = [
                    (PRIMITIVES[b][0], PRIMITIVES[b][1]) for _ in range(ft.length) for _, b in flat.leaves
                ]
                max_align, structs = _run_structs("<", codes)
                leaves_of = flat.get

                def enc_flat_array(obj: Any, out: bytearray) -> None:
                    vals = [x for e in get(obj) for x in leaves_of(e)]
                    out += structs[(len(out) - _ORIGIN) % max_align].pack(*vals)

                return enc_flat_array
        elem = self.element_encoder(ft.element())
        if ft.array == "fixed":

            def enc_array(obj: Any, out: bytearray) -> None:
                for e in get(obj):
                    elem(e, out)

            return enc_array

        def enc_seq(obj: Any, out: bytearray) -> None:
            v = get(obj)
            out += _ZEROS[(_ORIGIN - len(out)) % 4]
            out += u32.pack(len(v))
            for e in v:
                elem(e, out)

        return enc_seq

    def element_encoder(self, ft: FieldType) -> Encoder:
        if ft.is_nested:
            inner: list[Encoder] = []

            def enc_nested(v: Any, out: bytearray) -> None:
                if not inner:
                    inner.append(self.struct_encoder(ft.base))
                inner[0](v, out)

            return enc_nested
        if ft.is_string:
            u32 = self.u32

            def enc_string(v: str, out: bytearray) -> None:
                raw = v.encode("utf-8")
                out += _ZEROS[(_ORIGIN - len(out)) % 4]
                out += u32.pack(len(raw) + 1)
                out += raw
                out.append(0)

            return enc_string
        code, size = PRIMITIVES[ft.base]
        st = struct.Struct("<" + code)

        def enc_primitive(v: Any, out: bytearray) -> None:
            out += _ZEROS[(_ORIGIN - len(out)) % size]
            out += st.pack(v)

        return enc_primitive


# ------------------------------------------------------------------------------------------ checks
class _Checkers:
    """Checks what the encoders cannot see: the class of nested values, fixed-array lengths and bounds."""

    def __init__(self, classes: dict[str, type]) -> None:
        self.classes = classes
        self.cache: dict[str, Callable[[Any, str], None]] = {}

    def struct_checker(self, name: str) -> Callable[[Any, str], None]:
        chk = self.cache.get(name)
        if chk is not None:
            return chk
        cls = self.classes[name]
        checks = [self.field_checker(f.name, f.type) for f in _spec(cls).fields]
        checks = [c for c in checks if c is not None]

        def check(obj: Any, path: str) -> None:
            if type(obj) is not cls:
                raise ValueError(f"{path or 'value'}: expected {name}, got {type(obj).__name__}")
            for c in checks:
                c(obj, path)

        self.cache[name] = check
        return check

    def field_checker(self, fname: str, ft: FieldType) -> Callable[[Any, str], None] | None:
        nested = ft.is_nested
        sbound = ft.string_bound
        needs_elem = nested or sbound is not None
        if ft.array is None and not needs_elem:
            return None

        def check_elem(v: Any, path: str) -> None:
            if nested:
                self.struct_checker(ft.base)(v, path)
            elif sbound is not None:
                if not isinstance(v, str):
                    raise ValueError(f"{path}: expected str, got {type(v).__name__}")
                if len(v.encode("utf-8")) > sbound:
                    raise ValueError(f"{path}: string exceeds its bound {sbound}")

        def check(obj: Any, path: str) -> None:
            v = getattr(obj, fname)
            p = f"{path}.{fname}" if path else fname
            if ft.array is None:
                check_elem(v, p)
                return
            if not isinstance(v, list | tuple | bytes | bytearray):
                raise ValueError(f"{p}: expected a list for {ft}, got {type(v).__name__}")
            n = len(v)
            if ft.array == "fixed" and n != ft.length:
                raise ValueError(f"{p}: {ft} needs exactly {ft.length} elements, got {n}")
            if ft.array == "sequence" and ft.length is not None and n > ft.length:
                raise ValueError(f"{p}: {n} elements exceed the bound of {ft}")
            if needs_elem:
                for i, e in enumerate(v):
                    check_elem(e, f"{p}[{i}]")

        return check


class Codec:
    """encode/decode for one registry of classes (``pkg/Type`` -> class)."""

    def __init__(self, classes: dict[str, type]) -> None:
        self.classes = classes
        self._decoders = {"<": _Decoders(classes, "<"), ">": _Decoders(classes, ">")}
        self._encoders = _Encoders(classes)
        self._checkers = _Checkers(classes)

    def encode(self, obj: Any) -> bytes:
        cls = type(obj)
        name = getattr(cls, "__ros_name__", None)
        if name is None or self.classes.get(name) is not cls:
            raise TypeError(f"encode() needs an instance of a generated message class, got {cls.__name__}")
        self._checkers.struct_checker(name)(obj, "")
        out = bytearray(HEADER_CDR_LE)
        try:
            self._encoders.struct_encoder(name)(obj, out)
        except (struct.error, TypeError, AttributeError, OverflowError, UnicodeEncodeError) as exc:
            raise ValueError(
                f"cannot encode {name}: {exc} (a field has a value of the wrong type or range)"
            ) from exc
        return bytes(out)

    def decode(self, cls: type, data: bytes | bytearray | memoryview) -> Any:
        name = cls.__ros_name__
        if not isinstance(data, bytes):
            data = bytes(data)
        total = len(data)
        if total < 4:
            raise ValueError(
                f"cannot decode {name}: {total} bytes is shorter than the 4-byte encapsulation header"
            )
        enc = (data[0] << 8) | data[1]
        if enc == 0x0001:
            endian = "<"
        elif enc == 0x0000:
            endian = ">"
        else:
            label = ENCAPSULATIONS.get(enc, "unknown")
            raise ValueError(
                f"cannot decode {name}: unsupported encapsulation id 0x{enc:04x} ({label}); "
                "only CDR_LE (00 01) and CDR_BE (00 00), i.e. plain XCDR1, are supported"
            )
        end = total - (data[3] & 0x03)  # options: low 2 bits = number of padding bytes at the end
        try:
            obj, pos = self._decoders[endian].struct_decoder(name)(data, _ORIGIN, end)
        except _Malformed as e:
            path = ".".join(reversed(e.path)).replace(".[", "[")
            where = f" in field {path}" if path else ""
            raise ValueError(
                f"cannot decode {name}: {e.message}{where} (payload offset {e.offset} of {total} bytes)"
            ) from None
        trailing = end - pos
        if trailing > 3:
            raise ValueError(
                f"cannot decode {name}: {trailing} unexpected bytes after the end of the sample "
                f"(the sample ends at payload offset {pos}, the data has {total} bytes)"
            )
        return obj
