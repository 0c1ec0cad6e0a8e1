"""CDR (XCDR1) encoding and strict decoding of the generated message classes.

The payload format is the one of a DDS sample and of a rosbag2 MCAP record: a 4-byte encapsulation
header (2-byte big-endian representation id, 2-byte options) followed by the plain CDR body. ROS 2 uses
``CDR_LE`` (id 0x0001), i.e. header ``00 01 00 00``. Alignment is natural (up to 8 bytes for float64 /
int64) and counted from the start of the body, after the header.

What cyclonedds 11.0.1 (PyPI) does, as measured (see tests/python/test_msgs.py):

- ``IDL.serialize()`` uses XCDR2 only if the type "defaults to XCDR2", which it does when the type or a
  nested type is ``@appendable``/``@mutable`` or has ``Optional`` members. Our classes are all ``@final``
  with plain members, so the default is already XCDR1; ``encode`` passes ``use_version_2=False`` anyway.
  XCDR1 caps alignment at 8, XCDR2 at 4 (that would move every float64 after an odd 4-byte word).
- ``serialize()`` does NOT pad the payload to a multiple of 4 and leaves the options bytes at 00 00:
  std_msgs/Bool encodes to ``00 01 00 00 01`` (5 bytes), exactly like RustDDS' ``cdr_encoding::to_vec``
  (header 00 01 00 00 + body, no trailing padding). A DataWriter hands exactly those bytes to the C core;
  what a DataReader receives is reported by tests/python/dds_echo.py --probe (see its docstring).
- cyclonedds' own ``deserialize()`` is lenient: a truncated string or ``bytes`` member yields a short value
  instead of an error, a string length of 0 reads past its data, a bool byte of 2 reads as True. That is why
  ``decode`` below is our own bounds-checked reader; its result is the same class cyclonedds builds.

``decode`` accepts CDR_LE and CDR_BE (the two XCDR1 plain encodings); anything else (PL_CDR, XCDR2, ...) is
rejected. Trailing bytes are allowed only as up to 3 bytes of padding (the options' low 2 bits, when set,
say how many bytes at the end are padding); more than that means the data does not match the type.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

from cyclonedds.idl._support import Endianness

from ._parse import PRIMITIVES, FieldType, MsgSpec

_ORIGIN = 4  # alignment is counted from the end of the encapsulation header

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


class _Malformed(Exception):
    def __init__(self, message: str, offset: int) -> None:
        super().__init__(message)
        self.message = message
        self.offset = offset
        self.path: list[str] = []  # innermost first


Decoder = Callable[[bytes, int, int], tuple[Any, int]]


def _truncated(what: str, need: int, pos: int, end: int) -> _Malformed:
    return _Malformed(f"truncated: {what} needs {need} bytes, {max(0, end - pos)} left", pos)


class _Compiler:
    """Builds (and caches) one decoder function per (class, byte order)."""

    def __init__(self, classes_by_name: dict[str, type], endian: str) -> None:
        self.classes = classes_by_name
        self.e = endian
        self.u32 = struct.Struct(endian + "I")
        self.structs: dict[str, Decoder] = {}
        self.min_sizes: dict[str, int] = {}

    # Lower bound of the encoded size of one value (alignment ignored), used to reject absurd
    # sequence lengths before looping over them.
    def min_size(self, ft: FieldType) -> int:
        if ft.array == "fixed":
            return ft.length * self.min_size(ft.element())
        if ft.array == "sequence":
            return 4
        if ft.is_primitive:
            return PRIMITIVES[ft.base][1]
        if ft.is_string:
            return 5
        if ft.base not in self.min_sizes:
            spec: MsgSpec = self.classes[ft.base].__ros_spec__
            self.min_sizes[ft.base] = max(1, sum(self.min_size(f.type) for f in spec.fields))
        return self.min_sizes[ft.base]

    def struct_decoder(self, name: str) -> Decoder:
        dec = self.structs.get(name)
        if dec is not None:
            return dec
        cls = self.classes[name]
        spec: MsgSpec = cls.__ros_spec__
        fields = [(f.name, self.field_decoder(f.type)) for f in spec.fields]

        def decode_struct(buf: bytes, pos: int, end: int) -> tuple[Any, int]:
            values = {}
            for fname, fdec in fields:
                try:
                    values[fname], pos = fdec(buf, pos, end)
                except _Malformed as e:
                    e.path.append(fname)
                    raise
            return cls(**values), pos

        self.structs[name] = decode_struct
        return decode_struct

    def field_decoder(self, ft: FieldType) -> Decoder:
        if ft.array is None:
            return self.element_decoder(ft)
        if ft.is_primitive:
            return self.primitive_array_decoder(ft)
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
                    f"sequence length {count} needs at least {count * min_elem} bytes, {max(0, end - pos)} left",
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
        st = struct.Struct(self.e + ("B" if base == "bool" else code))
        align = size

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
            pos += (_ORIGIN - pos) % align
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
            raw = buf[pos : pos + n - 1]
            if bound is not None and len(raw) > bound:
                raise _Malformed(f"string of {len(raw)} bytes exceeds its bound {bound}", pos - 4)
            try:
                s = bytes(raw).decode("utf-8")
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
                return bytes(buf[pos : pos + nbytes]), pos + nbytes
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


class Codec:
    """encode/decode for one registry of classes."""

    def __init__(self, classes_by_name: dict[str, type]) -> None:
        self.classes = classes_by_name
        self._compilers = {"<": _Compiler(classes_by_name, "<"), ">": _Compiler(classes_by_name, ">")}
        self._checkers: dict[str, Callable[[Any, str], None]] = {}

    # ---------------------------------------------------------------- encode
    def _checker(self, name: str) -> Callable[[Any, str], None]:
        """Checks what cyclonedds' serializer only asserts (or ignores): array lengths and bounds."""
        chk = self._checkers.get(name)
        if chk is not None:
            return chk
        spec: MsgSpec = self.classes[name].__ros_spec__
        cls = self.classes[name]
        checks: list[Callable[[Any, str], None]] = []
        for f in spec.fields:
            checks.append(self._field_checker(f.name, f.type))

        def check(obj: Any, path: str) -> None:
            if not isinstance(obj, cls):
                raise ValueError(f"{path or 'value'}: expected {name}, got {type(obj).__name__}")
            for c in checks:
                c(obj, path)

        self._checkers[name] = check
        return check

    def _field_checker(self, fname: str, ft: FieldType) -> Callable[[Any, str], None]:
        nested = ft.is_nested
        sbound = ft.string_bound

        def check_elem(v: Any, path: str) -> None:
            if nested:
                self._checker(ft.base)(v, path)
            elif sbound is not None:
                if not isinstance(v, str):
                    raise ValueError(f"{path}: expected str, got {type(v).__name__}")
                if len(v.encode("utf-8")) > sbound:
                    raise ValueError(f"{path}: string exceeds its bound {sbound}")

        needs_elem = nested or sbound is not None

        def check(obj: Any, path: str) -> None:
            v = getattr(obj, fname)
            p = f"{path}.{fname}" if path else fname
            if ft.array is None:
                if needs_elem:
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

    def encode(self, obj: Any) -> bytes:
        cls = type(obj)
        name = getattr(cls, "__ros_name__", None)
        if name is None or self.classes.get(name) is not cls:
            raise TypeError(f"encode() needs an instance of a generated message class, got {cls.__name__}")
        self._checker(name)(obj, "")
        try:
            return cls.__idl__.serialize(obj, use_version_2=False, endianness=Endianness.Little)
        except Exception as exc:  # cyclonedds raises bare Exception/struct.error/AssertionError
            causes = []
            e: BaseException | None = exc
            while e is not None:
                causes.append(str(e) or type(e).__name__)
                e = e.__cause__ or e.__context__
            raise ValueError(f"cannot encode {name}: {': '.join(causes)}") from exc

    # ---------------------------------------------------------------- decode
    def decode(self, cls: type, data: bytes | bytearray | memoryview) -> Any:
        name = cls.__ros_name__
        if not isinstance(data, bytes | bytearray):
            data = bytes(data)
        total = len(data)
        if total < 4:
            raise ValueError(f"cannot decode {name}: {total} bytes is shorter than the 4-byte encapsulation header")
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
        padding = data[3] & 0x03
        end = total - padding
        try:
            obj, pos = self._compilers[endian].struct_decoder(name)(data, _ORIGIN, end)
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
                f"(sample ends at payload offset {pos}, data has {total} bytes)"
            )
        return obj
