#!/usr/bin/env python3
"""CDR cross-check between the Rust message types and abot_msgs_py, driven by a Rust test over stdin/stdout.

Each stdin line is a JSON object; each produces exactly one JSON line on stdout (flushed):

``{"type": "abot_msgs/LowState", "value": {...}, "cdr_hex": "000100..."}`` ->
``{"type", "decoded_equal", "bytes_equal", "python_cdr_hex", "error"}`` and, when the bytes differ,
``"diff"`` (first differing offset, lengths, and whether the difference is only trailing padding / the
header's options bytes). ``decoded_equal``: decode(rust bytes) == from_dict(value), floats compared exactly
(bit-for-bit except that NaN equals NaN). ``python_cdr_hex`` = encode(from_dict(value)).

``{"type": ..., "cdr_hex": "...", "expect_error": true}`` -> ``{"type", "rejected", "error"}``: whether decode
raised ValueError on that (malformed) payload, and its message.

A line that cannot be handled at all (bad JSON, unknown type) gets ``{"error": "..."}`` with everything else
null/false. Exits 0 at EOF.
"""

from __future__ import annotations

import json
import math
import struct
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "msgs" / "python"))

import abot_msgs_py as msgs  # noqa: E402


def exactly_equal(a: Any, b: Any) -> bool:
    """Structural equality of to_dict trees; floats bit-exact (0.0 != -0.0) but NaN == NaN."""
    if isinstance(a, float) or isinstance(b, float):
        if not (isinstance(a, float) and isinstance(b, float)):
            return False
        if math.isnan(a) and math.isnan(b):
            return True
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(exactly_equal(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return (
            isinstance(b, list)
            and len(a) == len(b)
            and all(exactly_equal(x, y) for x, y in zip(a, b, strict=True))
        )
    return type(a) is type(b) and a == b


def describe_diff(py: bytes, rust: bytes) -> dict[str, Any]:
    first = next((i for i in range(min(len(py), len(rust))) if py[i] != rust[i]), min(len(py), len(rust)))
    header_only = len(py) == len(rust) and all(py[i] == rust[i] for i in range(len(py)) if i not in (2, 3))
    shorter, longer = (py, rust) if len(py) <= len(rust) else (rust, py)
    padding_only = (
        len(longer) - len(shorter) <= 3
        and longer[4 : len(shorter)] == shorter[4:]
        and longer[:2] == shorter[:2]
        and len(shorter) >= 4
    )
    return {
        "first_offset": first,
        "python_len": len(py),
        "rust_len": len(rust),
        "python_byte": py[first] if first < len(py) else None,
        "rust_byte": rust[first] if first < len(rust) else None,
        "only_header_options": header_only,
        "only_trailing_padding_or_options": padding_only or header_only,
    }


def check(req: dict[str, Any]) -> dict[str, Any]:
    type_name = req.get("type")
    cls = msgs.get(type_name)
    try:
        rust = bytes.fromhex(req.get("cdr_hex", ""))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"cdr_hex is not hex: {exc}") from None

    if req.get("expect_error"):
        try:
            msgs.decode(cls, rust)
        except ValueError as exc:
            return {"type": type_name, "rejected": True, "error": str(exc)}
        return {"type": type_name, "rejected": False, "error": None}

    out: dict[str, Any] = {
        "type": type_name,
        "decoded_equal": False,
        "bytes_equal": False,
        "python_cdr_hex": None,
        "error": None,
    }
    errors = []
    expected = msgs.from_dict(cls, req.get("value", {}))
    try:
        py = msgs.encode(expected)
        out["python_cdr_hex"] = py.hex()
        out["bytes_equal"] = py == rust
        if py != rust:
            out["diff"] = describe_diff(py, rust)
    except ValueError as exc:
        errors.append(f"encode: {exc}")
    try:
        decoded = msgs.decode(cls, rust)
        out["decoded_equal"] = exactly_equal(msgs.to_dict(decoded), msgs.to_dict(expected))
    except ValueError as exc:
        errors.append(f"decode: {exc}")
    if errors:
        out["error"] = "; ".join(errors)
    return out


def main() -> int:
    for line in sys.stdin:
        if not line.strip():
            continue
        req: Any = None
        try:
            req = json.loads(line)
            if not isinstance(req, dict):
                raise ValueError("each line must be a JSON object")
            result = check(req)
        except (ValueError, KeyError, TypeError) as exc:
            message = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
            req_type = req.get("type") if isinstance(req, dict) else None
            if isinstance(req, dict) and req.get("expect_error"):
                # Not a decode rejection (e.g. unknown type): do not claim the sample was rejected.
                result = {"type": req_type, "rejected": False, "error": message}
            else:
                result = {
                    "type": req_type,
                    "decoded_equal": False,
                    "bytes_equal": False,
                    "python_cdr_hex": None,
                    "error": message,
                }
        sys.stdout.write(json.dumps(result) + "\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
