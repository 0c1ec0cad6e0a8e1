"""Tests of abot_msgs_py (the Python message types generated from msgs/**/*.msg) and its CDR codec."""

from __future__ import annotations

import json
import math
import os
import random
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "msgs" / "python"))

import abot_msgs_py as msgs  # noqa: E402
from abot_msgs_py import MsgParseError, parse_msg  # noqa: E402
from abot_msgs_py._parse import INT_RANGES, find_msg_files  # noqa: E402

PY = sys.executable
HERE = Path(__file__).resolve().parent
ALL = msgs.all_types()
NAMES = sorted(ALL)


# ---------------------------------------------------------------------------------------- helpers
_STRINGS = ["", "a", "base", "FL_foot", "héllo", "日本語", "x" * 37, "with space", "tab\tquote\"'"]


def rand_scalar(ft, rng: random.Random):
    base = ft.base
    if ft.is_nested:
        return rand_message(ALL[base], rng)
    if base == "string":
        s = rng.choice(_STRINGS)
        if ft.string_bound is not None:
            s = s.encode()[: ft.string_bound].decode("utf-8", "ignore")
        return s
    if base == "bool":
        return rng.random() < 0.5
    if base == "float64":
        return rng.choice(
            [rng.uniform(-1e6, 1e6), rng.uniform(-1, 1), -0.0, 1e-310, math.inf, -math.inf, 0.1]
        )
    if base == "float32":
        v = rng.choice([rng.uniform(-1e4, 1e4), -0.0, math.inf, 0.1, 3.0e38])
        return struct.unpack("<f", struct.pack("<f", v))[0]
    lo, hi = INT_RANGES[base]
    return rng.choice([lo, hi, 0, rng.randint(lo, hi)])


def rand_value(ft, rng: random.Random):
    if ft.array is None:
        return rand_scalar(ft, rng)
    if ft.array == "fixed":
        n = ft.length
    else:
        n = rng.randint(0, 5 if ft.length is None else min(5, ft.length))
    if ft.is_byte_like:
        return bytes(rng.randrange(256) for _ in range(n))
    return [rand_scalar(ft.element(), rng) for _ in range(n)]


def rand_message(cls, rng: random.Random):
    return cls(**{f.name: rand_value(f.type, rng) for f in cls.__ros_spec__.fields})


def reference_encode(obj) -> bytes:
    """cyclonedds' own serializer, forced to XCDR1 little-endian."""
    from cyclonedds.idl._support import Endianness

    return type(obj).__idl__.serialize(obj, use_version_2=False, endianness=Endianness.Little)


# ---------------------------------------------------------------------------------------- parsing
def test_every_msg_file_parses_and_builds():
    files = find_msg_files(msgs.MSGS_DIR)
    assert len(files) >= 30
    for package, path in files:
        name = f"{package}/{path.stem}"
        assert name in ALL, name
        assert msgs.spec(name).path == path
    assert len(ALL) == len(files)
    for required in [
        "abot_msgs/LowState",
        "abot_msgs/LowCmd",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Twist",
        "sensor_msgs/PointCloud2",
        "rosgraph_msgs/Clock",
        "nav_msgs/Odometry",
    ]:
        assert required in ALL


@pytest.mark.parametrize("name", NAMES)
def test_type_names(name):
    cls = ALL[name]
    pkg, typ = name.split("/")
    assert cls.__idl_typename__ == f"{pkg}::msg::dds_::{typ}_"
    assert cls.__ros_name__ == name
    assert cls.__name__ == typ
    assert msgs.get(name) is cls
    assert msgs.get(f"{pkg}/msg/{typ}") is cls
    assert msgs.get(f"{pkg}::msg::dds_::{typ}_") is cls
    assert msgs.get(cls) is cls
    assert getattr(getattr(msgs, pkg), typ) is cls


def test_get_unknown_type():
    with pytest.raises(KeyError, match="unknown message type"):
        msgs.get("abot_msgs/LowStat")
    with pytest.raises(KeyError):
        msgs.get("nope/msg/Nothing")


def test_parse_full_syntax():
    text = """
# comment line
uint8 MODE_A=1        # constant with comment
int32 NEG = -5
string GREETING="hi # not a comment"
float64 PI=3.14159
bool FLAG=true
std_msgs/Header header
Point p                       # same-package type
other_pkg/msg/Thing thing     # pkg/msg/Type form
float64 w 1
float32[3] v [1, 2.5, -3]
string<=8 short "abc"
string[] names ["a", "b,c"]
int16[<=4] few
uint8[16] raw
bool ok True
char c 65
byte b
"""
    spec = parse_msg("demo_msgs", "Demo", text)
    consts = {c.name: c.value for c in spec.constants}
    assert consts == {"MODE_A": 1, "NEG": -5, "GREETING": "hi # not a comment", "PI": 3.14159, "FLAG": True}
    fields = {f.name: f for f in spec.fields}
    assert list(fields) == ["header", "p", "thing", "w", "v", "short", "names", "few", "raw", "ok", "c", "b"]
    assert fields["header"].type.base == "std_msgs/Header"
    assert fields["p"].type.base == "demo_msgs/Point"
    assert fields["thing"].type.base == "other_pkg/Thing"
    assert fields["w"].default == 1.0
    assert fields["v"].type.array == "fixed" and fields["v"].type.length == 3
    assert fields["v"].default == [1.0, 2.5, -3.0]
    assert fields["short"].type.string_bound == 8 and fields["short"].default == "abc"
    assert fields["names"].type.array == "sequence" and fields["names"].default == ["a", "b,c"]
    assert fields["few"].type.array == "sequence" and fields["few"].type.length == 4
    assert fields["raw"].type.is_byte_like
    assert fields["ok"].default is True
    assert fields["c"].default == 65
    assert str(fields["few"].type) == "int16[<=4]"
    assert spec.dds_name == "demo_msgs::msg::dds_::Demo_"


def test_empty_message_gets_rosidl_dummy_member():
    spec = parse_msg("demo_msgs", "Empty", "# nothing\n")
    assert [f.name for f in spec.fields] == ["structure_needs_at_least_one_member"]
    assert spec.fields[0].type.base == "uint8"


@pytest.mark.parametrize(
    "line",
    [
        "float64",
        "float64 X=",
        "uint8 big=300",
        "uint8 BIG=300",
        "float64[2] v [1, 2, 3]",
        "int32 x 1.5",
        "bool b maybe",
        "Foo[] FOO=1",
        "float64 BadName",
        "float64 a\nfloat64 a",
        "int8<=3 x",
        "float64[0] x",
        "geometry_msgs/Point p 1",
    ],
)
def test_parse_errors(line):
    with pytest.raises(MsgParseError):
        parse_msg("demo_msgs", "Bad", line)


# ---------------------------------------------------------------------------------------- defaults
def test_defaults():
    q = msgs.get("geometry_msgs/Quaternion")()
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
    ls = msgs.get("abot_msgs/LowState")()
    assert ls.imu_orientation.w == 1.0
    assert len(ls.motor_state) == 12 and ls.motor_state[0].q == 0.0
    assert ls.motor_state[0] is not ls.motor_state[1]
    assert ls.foot_force == [0.0] * 4 and ls.foot_names == [""] * 4
    assert ls.header.stamp.sec == 0 and ls.header.frame_id == ""
    imu = msgs.get("sensor_msgs/Imu")()
    assert imu.orientation.w == 1.0 and imu.orientation_covariance == [0.0] * 9
    pc = msgs.get("sensor_msgs/PointCloud2")()
    assert pc.data == b"" and pc.fields == [] and pc.is_dense is False
    jt = msgs.get("abot_msgs/JointTargets")()
    assert jt.q == [] and jt.joint_names == []
    a, b = msgs.get("abot_msgs/JointTargets")(), msgs.get("abot_msgs/JointTargets")()
    a.q.append(1.0)
    assert b.q == []  # no shared mutable defaults


def test_constants():
    LowCmd = msgs.get("abot_msgs/LowCmd")
    assert LowCmd.MODE_PASSIVE == 0 and LowCmd.MODE_SERVO == 1
    assert LowCmd.__ros_constants__ == {"MODE_PASSIVE": 0, "MODE_SERVO": 1}
    assert LowCmd().MODE_SERVO == 1
    BridgeStatus = msgs.get("abot_msgs/BridgeStatus")
    assert BridgeStatus.WATCHDOG_PASSIVE == 3
    PointField = msgs.get("sensor_msgs/PointField")
    assert PointField.FLOAT64 == 8 and PointField.INT8 == 1
    # Constants are not fields: not serialized, not in to_dict.
    assert "MODE_SERVO" not in msgs.to_dict(LowCmd())


# ---------------------------------------------------------------------------------------- encode / decode
@pytest.mark.parametrize("name", NAMES)
def test_default_round_trip(name):
    cls = ALL[name]
    obj = cls()
    data = msgs.encode(obj)
    assert data[:4] == b"\x00\x01\x00\x00"
    assert data == reference_encode(obj)
    assert msgs.decode(name, data) == obj
    # cyclonedds reads our bytes the same way (it gives uint8 sequences as lists, hence to_dict)
    assert msgs.to_dict(cls.__idl__.deserialize(data)) == msgs.to_dict(obj)


@pytest.mark.parametrize("name", NAMES)
def test_random_round_trip_matches_cyclonedds(name):
    cls = ALL[name]
    rng = random.Random(zlib.crc32(name.encode()))
    for _ in range(25):
        obj = rand_message(cls, rng)
        data = msgs.encode(obj)
        assert data == reference_encode(obj), name
        assert msgs.decode(cls, data) == obj
        assert msgs.to_dict(cls.__idl__.deserialize(data)) == msgs.to_dict(obj)
        # dict round trip, through JSON
        d = json.loads(json.dumps(msgs.to_dict(obj)))
        assert msgs.encode(msgs.from_dict(name, d)) == data


EVERYTHING = """
uint8 K=7
bool a
byte b
char c
int8 d
uint8 e
int16 f
uint16 g
int32 h
uint32 i
int64 j
uint64 k
float32 l
float64 m
string n
string<=5 o
bool[3] aa
byte[2] ab
char[3] ac
int8[2] ad
uint8[5] ae
int16[3] af
uint64[2] ag
float32[3] ah
float64[2] ai
string[2] aj
string<=4[2] ak
geometry_msgs/Point[2] al
std_msgs/Header[2] am
bool[] ba
byte[] bb
char[] bc
int8[] bd
uint8[] be
int16[] bf
uint32[] bg
int64[] bh
float32[] bi
float64[] bj
string[] bk
geometry_msgs/Quaternion[] bl
abot_msgs/KeyValue[] bm
uint8[<=3] ca
float64[<=2] cb
string[<=2] cc
std_msgs/Header[<=2] cd
int16 z 5
"""


def synthetic():
    """A type with every supported field kind, registered with a codec of its own."""
    from abot_msgs_py._build import build_class
    from abot_msgs_py._cdr import Codec

    classes = dict(ALL)
    spec = parse_msg("demo_msgs", "Everything", EVERYTHING)
    cls = build_class(spec, classes)
    classes[spec.full_name] = cls
    cls.__ros_registry__ = classes
    return cls, Codec(classes)


def test_every_field_kind_round_trips_like_cyclonedds():
    cls, codec = synthetic()
    assert cls.K == 7 and cls().z == 5 and cls().ae == bytes(5) and cls().ac == bytes(3)
    rng = random.Random(11)
    for _ in range(200):
        obj = rand_message(cls, rng)
        data = codec.encode(obj)
        assert data == reference_encode(obj)
        assert codec.decode(cls, data) == obj
        assert msgs.to_dict(cls.__idl__.deserialize(data)) == msgs.to_dict(obj)
        for n in range(4, len(data) - 3, 7):
            with pytest.raises(ValueError):
                codec.decode(cls, data[:n])
    big = rand_message(cls, rng)
    big.ca = b"1234"
    with pytest.raises(ValueError, match="bound"):
        codec.encode(big)
    big = rand_message(cls, rng)
    big.o = "toolong"
    with pytest.raises(ValueError, match="bound"):
        codec.encode(big)


_DDS_SCRIPT = """
import sys, time
sys.path.insert(0, sys.argv[1])
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
import abot_msgs_py as m
dp = DomainParticipant(int(sys.argv[2]))
qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.Durability.TransientLocal,
          Policy.History.KeepLast(10))
pairs = []
for name, cls in m.all_types().items():
    topic = Topic(dp, "rt/test_" + name.replace("/", "_"), cls)
    pairs.append((cls, DataWriter(dp, topic, qos=qos), DataReader(dp, topic, qos=qos)))
pc = m.get("sensor_msgs/PointCloud2")(data=bytes(range(256)) * 4, height=1, width=1024)
ls = m.get("abot_msgs/LowState")(seq=42, foot_names=["FL", "FR", "RL", "RR"])
for cls, w, r in pairs:
    w.write(pc if cls is type(pc) else ls if cls is type(ls) else cls())
time.sleep(0.5)
for cls, w, r in pairs:
    got = [s for s in r.take(N=4) if s.sample_info.valid_data]
    want = pc if cls is type(pc) else ls if cls is type(ls) else cls()
    assert got == [want], (cls, got)
print("ok", len(pairs))
"""


def test_every_type_makes_a_dds_topic_and_round_trips_through_cyclonedds(ros_domain):
    env = dict(os.environ, CYCLONEDDS_URI=(ROOT / "launch_configs" / "cyclonedds-loopback.xml").as_uri())
    proc = subprocess.run(
        [PY, "-c", _DDS_SCRIPT, str(ROOT / "msgs" / "python"), str(ros_domain)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["ok", str(len(ALL))]


def test_layout_is_natural_alignment_from_body_start():
    """Hand-packed HandTarget: a float64 after a bool is aligned to 8 counting from the body start."""
    HandTarget = msgs.get("abot_msgs/HandTarget")
    obj = HandTarget()
    obj.header.stamp.sec, obj.header.stamp.nanosec = 5, 6
    obj.valid = True
    obj.position.x, obj.position.y, obj.position.z = 1.0, 2.0, 3.0
    obj.velocity.z = -1.5
    obj.confidence = 0.75
    obj.num_cameras = 2
    body = struct.pack("<iII", 5, 6, 1) + b"\0"  # stamp, frame_id "" = length 1 + NUL -> offset 13
    body += b"\x01"  # valid -> offset 14
    body += b"\0\0"  # pad to 16 (8-aligned relative to the body start)
    body += struct.pack("<3d3dd", 1.0, 2.0, 3.0, 0.0, 0.0, -1.5, 0.75) + struct.pack("<I", 2)
    expected = b"\x00\x01\x00\x00" + body
    assert msgs.encode(obj) == expected
    assert msgs.decode(HandTarget, expected) == obj


def test_header_and_string_layout():
    Header = msgs.get("std_msgs/Header")
    h = Header()
    h.stamp.sec, h.stamp.nanosec, h.frame_id = 1, 2, "ab"
    assert msgs.encode(h).hex() == "00010000" + "01000000" + "02000000" + "03000000" + "616200"


def test_no_trailing_padding_and_xcdr1_header():
    Bool = msgs.get("std_msgs/Bool")
    assert msgs.encode(Bool(data=True)) == b"\x00\x01\x00\x00\x01"
    assert reference_encode(Bool(data=True)) == b"\x00\x01\x00\x00\x01"
    # cyclonedds picks XCDR1 for our @final types by default; XCDR2 would have header 00 07.
    LowState = msgs.get("abot_msgs/LowState")
    assert LowState.__idl__.serialize(LowState())[:4] == b"\x00\x01\x00\x00"
    xcdr2 = LowState.__idl__.serialize(LowState(), use_version_2=True)
    assert xcdr2[:4] == b"\x00\x07\x00\x00" and len(xcdr2) != len(msgs.encode(LowState()))
    with pytest.raises(ValueError, match="0x0007"):
        msgs.decode(LowState, xcdr2)


def test_padding_accepted():
    Bool = msgs.get("std_msgs/Bool")
    data = msgs.encode(Bool(data=True))
    # what cyclonedds puts on the wire: zero-padded to 4 bytes, options left 00 00
    assert msgs.decode(Bool, data + b"\0\0\0").data is True
    # padding recorded in the options' low 2 bits
    assert msgs.decode(Bool, b"\x00\x01\x00\x03\x01\x00\x00\x00").data is True
    with pytest.raises(ValueError, match="unexpected bytes"):
        msgs.decode(Bool, data + b"\0\0\0\0")
    with pytest.raises(ValueError, match="truncated"):
        msgs.decode(Bool, b"\x00\x01\x00\x03\x01")  # options claim 3 padding bytes that are not there


def test_big_endian_accepted():
    Time = msgs.get("builtin_interfaces/Time")
    assert msgs.decode(Time, b"\x00\x00\x00\x00" + struct.pack(">iI", -3, 7)) == Time(sec=-3, nanosec=7)


def test_truncated_lowstate_rejected_at_every_length():
    LowState = msgs.get("abot_msgs/LowState")
    obj = rand_message(LowState, random.Random(1))
    data = msgs.encode(obj)
    for n in range(len(data)):
        with pytest.raises(ValueError, match="abot_msgs/LowState") as exc:
            msgs.decode(LowState, data[:n])
        assert "truncated" in str(exc.value) or "shorter" in str(exc.value) or "exceeds" in str(exc.value)
    msg = str(pytest.raises(ValueError, msgs.decode, LowState, data[:100]).value)
    assert "motor_state[" in msg and "payload offset" in msg


def test_sequence_length_larger_than_data_rejected():
    JointState = msgs.get("sensor_msgs/JointState")
    js = JointState(name=["a", "b"], position=[1.0, 2.0], velocity=[], effort=[])
    data = bytearray(msgs.encode(js))
    # header: stamp (8) + frame_id (4 + 1) -> name count at body offset 16 (payload offset 20)
    count_at = 20
    assert struct.unpack_from("<I", data, count_at)[0] == 2
    for bad in (3, 1000, 0xFFFFFFFF):
        struct.pack_into("<I", data, count_at, bad)
        with pytest.raises(ValueError, match="sensor_msgs/JointState.*(sequence length|exceeds|truncated)"):
            msgs.decode(JointState, bytes(data))
    PointCloud2 = msgs.get("sensor_msgs/PointCloud2")
    pc = PointCloud2(data=b"\x01\x02\x03")
    raw = bytearray(msgs.encode(pc))
    at = raw.rfind(struct.pack("<I", 3) + b"\x01\x02\x03")
    struct.pack_into("<I", raw, at, 5)  # 3 data bytes + is_dense = 4 bytes left
    with pytest.raises(ValueError, match="sequence length 5 of uint8 needs 5 bytes, 4 left in field data"):
        msgs.decode(PointCloud2, bytes(raw))


@pytest.mark.parametrize(
    "payload,what",
    [
        (b"", "shorter than the 4-byte"),
        (b"\x00\x01\x00", "shorter than the 4-byte"),
        (b"\x00\x07\x00\x00\x01", "0x0007 \\(CDR2_LE\\)"),
        (b"\x00\x03\x00\x00\x01", "0x0003 \\(PL_CDR_LE\\)"),
        (b"\x01\x01\x00\x00\x01", "0x0101"),
        (b"\x00\x01\x00\x00\x02", "invalid bool"),
        (b"\x00\x01\x00\x00", "truncated"),
    ],
)
def test_malformed_bool_payloads(payload, what):
    with pytest.raises(ValueError, match="std_msgs/Bool.*" + what):
        msgs.decode("std_msgs/Bool", payload)


@pytest.mark.parametrize(
    "body,what",
    [
        (struct.pack("<I", 0), "string length 0"),
        (struct.pack("<I", 3) + b"ab!", "not NUL-terminated"),
        (struct.pack("<I", 3) + b"\xff\xfe\0", "not valid UTF-8"),
        (struct.pack("<I", 9) + b"ab\0", "exceeds"),
    ],
)
def test_malformed_strings(body, what):
    with pytest.raises(ValueError, match=what):
        msgs.decode("std_msgs/String", b"\x00\x01\x00\x00" + body)


def test_encode_errors():
    LowState = msgs.get("abot_msgs/LowState")
    bad = LowState()
    bad.foot_force = [1.0, 2.0]
    with pytest.raises(ValueError, match="foot_force.*exactly 4"):
        msgs.encode(bad)
    bad = LowState()
    bad.seq = -1
    with pytest.raises(ValueError, match="cannot encode abot_msgs/LowState"):
        msgs.encode(bad)
    bad = LowState()
    bad.imu_orientation = msgs.get("geometry_msgs/Vector3")()
    with pytest.raises(ValueError, match="imu_orientation: expected geometry_msgs/Quaternion"):
        msgs.encode(bad)
    with pytest.raises(TypeError):
        msgs.encode({"seq": 1})


def test_dds_hooks_use_the_strict_codec():
    LowState = msgs.get("abot_msgs/LowState")
    obj = rand_message(LowState, random.Random(3))
    assert obj.serialize() == msgs.encode(obj)  # what DataWriter.write() calls
    assert LowState.deserialize(msgs.encode(obj)) == obj  # what DataReader.take() calls
    with pytest.raises(ValueError, match="cannot decode abot_msgs/LowState"):
        LowState.deserialize(msgs.encode(obj)[:-9])


# ---------------------------------------------------------------------------------------- dicts
def test_dict_shapes():
    Clock = msgs.get("rosgraph_msgs/Clock")
    assert msgs.to_dict(Clock()) == {"clock": {"sec": 0, "nanosec": 0}}
    PointCloud2 = msgs.get("sensor_msgs/PointCloud2")
    d = msgs.to_dict(PointCloud2(data=b"\x00\xff"))
    assert d["data"] == [0, 255] and d["fields"] == []
    pc = msgs.from_dict(
        "sensor_msgs/PointCloud2", {"data": [1, 2, 3], "fields": [{"name": "x", "datatype": 7}]}
    )
    assert pc.data == b"\x01\x02\x03" and pc.fields[0].datatype == 7 and pc.fields[0].count == 0
    ls = msgs.from_dict("abot_msgs/LowState", {"seq": 3})
    assert ls.seq == 3 and ls.imu_orientation.w == 1.0
    json.dumps(msgs.to_dict(msgs.get("nav_msgs/Odometry")()))


@pytest.mark.parametrize(
    "d,what",
    [
        ({"seqq": 1}, "unknown field"),
        ({"seq": -1}, "out of range"),
        ({"seq": 1.5}, "expected an integer"),
        ({"seq": True}, "expected an integer"),
        ({"foot_force": [1.0]}, "exactly 4"),
        ({"foot_names": [1, 2, 3, 4]}, "expected a string"),
        ({"header": {"stamp": {"sec": "1"}}}, "header.stamp.sec"),
        ({"imu_orientation": [0, 0, 0, 1]}, "expected an object"),
        ({"motor_state": [{}] * 11}, "exactly 12"),
    ],
)
def test_from_dict_errors(d, what):
    with pytest.raises(ValueError, match=what):
        msgs.from_dict("abot_msgs/LowState", d)


def test_from_dict_floats():
    assert math.isnan(msgs.from_dict("geometry_msgs/Point", {"x": None}).x)  # serde_json's NaN
    assert msgs.from_dict("geometry_msgs/Point", {"x": 1}).x == 1.0
    with pytest.raises(ValueError):
        msgs.from_dict("geometry_msgs/Point", {"x": "1"})


# ---------------------------------------------------------------------------------------- cdr_check.py
def run_cdr_check(lines: list[dict]) -> list[dict]:
    proc = subprocess.run(
        [PY, str(HERE / "cdr_check.py")],
        input="".join(json.dumps(x) + "\n" for x in lines),
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return [json.loads(x) for x in proc.stdout.splitlines()]


def test_cdr_check_tool():
    LowState = msgs.get("abot_msgs/LowState")
    obj = rand_message(LowState, random.Random(7))
    obj.foot_force[0] = math.nan
    good = msgs.encode(obj)
    value = json.loads(json.dumps(msgs.to_dict(obj)).replace("NaN", "null"))
    bool_padded = "0001000001000000"
    out = run_cdr_check(
        [
            {"type": "abot_msgs/LowState", "value": value, "cdr_hex": good.hex()},
            {"type": "std_msgs/Bool", "value": {"data": True}, "cdr_hex": bool_padded},
            {"type": "std_msgs/Bool", "value": {"data": False}, "cdr_hex": "0001000001"},
            {"type": "abot_msgs/LowState", "cdr_hex": good[:-20].hex(), "expect_error": True},
            {"type": "abot_msgs/LowState", "cdr_hex": good.hex(), "expect_error": True},
            {"type": "no/Such", "value": {}, "cdr_hex": ""},
        ]
    )
    assert len(out) == 6
    assert out[0]["decoded_equal"] and out[0]["bytes_equal"] and out[0]["error"] is None
    assert out[0]["python_cdr_hex"] == good.hex()
    assert out[1]["decoded_equal"] and not out[1]["bytes_equal"]
    assert out[1]["diff"]["first_offset"] == 5 and out[1]["diff"]["only_trailing_padding_or_options"]
    assert not out[2]["decoded_equal"] and not out[2]["bytes_equal"]
    assert out[2]["diff"]["first_offset"] == 4 and not out[2]["diff"]["only_trailing_padding_or_options"]
    assert out[3]["rejected"] and "abot_msgs/LowState" in out[3]["error"]
    assert out[4] == {"type": "abot_msgs/LowState", "rejected": False, "error": None}
    assert "unknown message type" in out[5]["error"]


# ---------------------------------------------------------------------------------------- DDS on loopback
def test_dds_echo_on_loopback(ros_domain):
    """An echo process and a ping process (both dds_echo.py) on an exclusive domain, pinned to loopback."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain))
    env.pop("CYCLONEDDS_URI", None)  # the script must pick the loopback config itself
    script = str(HERE / "dds_echo.py")
    common = ["--type", "abot_msgs/LowState"]
    echo = subprocess.Popen(
        [PY, script, *common, "--sub", "/t_ping", "--pub", "/t_pong", "--count", "20"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert echo.stdout.readline().strip() == "ready"
        ping = subprocess.run(
            [PY, script, *common, "--ping", "20", "--pub", "/t_ping", "--sub", "/t_pong"],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        lines = ping.stdout.splitlines()
        assert ping.returncode == 0, ping.stdout + ping.stderr
        assert lines[0] == "ready"
        result = json.loads(lines[-1])
        assert result["n"] == 20 and result["lost"] == 0
        assert echo.wait(timeout=10) == 0  # exits by itself after --count echoes
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()


def test_dds_echo_exits_on_sigterm(ros_domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain))
    echo = subprocess.Popen(
        [PY, str(HERE / "dds_echo.py"), "--type", "std_msgs/Bool", "--sub", "/a", "--pub", "/b"],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert echo.stdout.readline().strip() == "ready"
        echo.terminate()
        assert echo.wait(timeout=10) == 0
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()


@pytest.mark.parametrize("store", ["ROS2_JAZZY", "ROS2_HUMBLE"])
def test_every_standard_type_matches_ros2_field_for_field(store):
    """Every type of msgs/std (written from the documented layouts) against rosbags' copy of that
    ROS 2 release's definitions: same fields, same order, same types and array shapes, same
    constants."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(getattr(Stores, store))
    checked = []
    for name, cls in msgs.all_types().items():
        s = cls.__ros_spec__
        if s.package in ("abot_msgs", "unitree_go"):  # ours, and a vendor's (not in ROS 2's releases)
            continue
        consts, fields = ts.fielddefs[f"{s.package}/msg/{s.name}"]
        theirs = []
        for fname, (kind, detail) in fields:
            if kind.name == "BASE":
                theirs.append((fname, detail[0], None, None))
            elif kind.name == "NAME":
                theirs.append((fname, detail.replace("/msg/", "/"), None, None))
            else:
                (ekind, edetail), length = detail
                base = edetail[0] if ekind.name == "BASE" else edetail.replace("/msg/", "/")
                shape = "fixed" if kind.name == "ARRAY" else "sequence"
                theirs.append((fname, base, shape, length or None))
        ours = [(f.name, f.type.base, f.type.array, f.type.length) for f in s.fields]
        ours = [(n, {"byte": "octet", "char": "uint8"}.get(b, b), a, ln) for n, b, a, ln in ours]
        theirs = [(n, {"byte": "octet", "char": "uint8"}.get(b, b), a, ln) for n, b, a, ln in theirs]
        assert ours == theirs, f"{name}: ours {ours}\nROS 2 {store}: {theirs}"
        assert sorted((c.name, c.value) for c in s.constants) == sorted((c[0], c[2]) for c in consts), name
        checked.append(name)
    assert "tf2_msgs/TFMessage" in checked and len(checked) >= 20, checked
