"""The declaration files both languages read: msgs/topics.yaml (abot_msgs_py.topics) and the robot
profile urdf/tutu.yaml (abot_msgs_py.profile), against each other, the URDF and the README.

.venv/bin/python -m pytest tests/python/test_declarations.py
"""

from __future__ import annotations

import copy
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "msgs" / "python"))

from cyclonedds.qos import Policy, Qos
from cyclonedds.util import duration

from abot_msgs_py import topics
from abot_msgs_py.profile import KINDS, PROFILE_FILE, RobotProfile, joint_kind

README = ROOT / "README.md"
URDF = ROOT / "urdf" / "tutu.urdf"
TABLE_HEADER = "| topic | type | rate | producer | consumers |"

PROFILE = RobotProfile.load()


# --- README ---------------------------------------------------------------------------------------


def readme_topic_rows() -> list[tuple[str, str, str]]:
    """(topic, type, rate cell) per topic of the README's topic table (a row may list several topics)."""
    lines = README.read_text().splitlines()
    assert TABLE_HEADER in lines, f"no topic table ({TABLE_HEADER}) in {README}"
    start = lines.index(TABLE_HEADER) + 2  # past the header and the |---| line
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        assert len(cells) == 5, f"README topic table: not 5 cells: {line}"
        names = re.findall(r"`([^`]+)`", cells[0])
        type_match = re.match(r"`([^`]+)`", cells[1])
        assert names and type_match, f"README topic table: no `topic` or `pkg/Name` in: {line}"
        rows += [(name, type_match.group(1), cells[2]) for name in names]
    return rows


def test_the_readme_topic_table_lists_exactly_the_declared_topics():
    rows = readme_topic_rows()
    listed = [name for name, _, _ in rows]
    assert len(listed) == len(set(listed)), (
        f"listed twice: {sorted({n for n in listed if listed.count(n) > 1})}"
    )
    declared = [t.name for t in topics.ALL]
    assert sorted(listed) == sorted(declared), (
        f"only in the README: {sorted(set(listed) - set(declared))}; "
        f"only in msgs/topics.yaml: {sorted(set(declared) - set(listed))}"
    )
    for name, type_name, rate in rows:
        t = topics.by_name(name)
        assert type_name == t.type, f"README: {name} is {type_name}, declared {t.type}"
        if t.rate_hz is not None:
            assert rate.startswith(f"{t.rate_hz:g} Hz"), (
                f"README: {name} at {rate!r}, declared {t.rate_hz:g} Hz"
            )


# --- rates ----------------------------------------------------------------------------------------


def test_declared_rates_are_the_profile_loop_rates():
    motor = [topics.TUTU_LOWSTATE, topics.TUTU_LOWCMD, topics.LOWSTATE, topics.CLOCK]
    for t in motor:
        assert t.rate_hz == PROFILE.motor_hz, (
            f"{t.name}: {t.rate_hz} Hz, the motor loop {PROFILE.motor_hz} Hz"
        )
    joint_targets = [t for t in topics.ALL if t.name.startswith("/joint_targets/")]
    assert joint_targets, "no /joint_targets/* declared"
    for t in [topics.ARBITER_COMMAND, *joint_targets]:
        assert t.rate_hz == PROFILE.decision_hz, (
            f"{t.name}: {t.rate_hz} Hz, the decision tick {PROFILE.decision_hz} Hz"
        )


# --- profile against the URDF ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def urdf_root() -> ET.Element:
    return ET.parse(URDF).getroot()


def actuated_joints(root: ET.Element) -> dict[str, ET.Element]:
    return {j.get("name"): j for j in root.findall("joint") if j.get("type") != "fixed"}


def test_motor_order_is_every_actuated_urdf_joint_once(urdf_root):
    actuated = actuated_joints(urdf_root)
    for name in PROFILE.motor_order:
        assert name in actuated, f"motor_order: {name} is not an actuated joint of {URDF.name}"
        assert actuated[name].get("type") == "revolute", name
    assert sorted(PROFILE.motor_order) == sorted(actuated)
    assert len(set(PROFILE.motor_order)) == len(PROFILE.motor_order) == 12


def test_foot_order_names_urdf_links(urdf_root):
    links = {link.get("name") for link in urdf_root.findall("link")}
    assert len(set(PROFILE.foot_order)) == len(PROFILE.foot_order) == 4
    for foot in PROFILE.foot_order:
        assert foot in links, f"foot_order: {foot} is not a link of {URDF.name}"


def test_every_pose_is_inside_the_urdf_limits_of_every_joint_of_its_kind(urdf_root):
    actuated = actuated_joints(urdf_root)
    assert {joint_kind(n) for n in actuated} == set(KINDS), "every URDF joint is of a kind, every kind used"
    assert set(PROFILE.poses) >= {"nominal", "lying"}
    for pose, by_kind in PROFILE.poses.items():
        assert set(by_kind) == set(KINDS), pose
        for name, joint in actuated.items():
            limit = joint.find("limit")
            lower, upper = float(limit.get("lower")), float(limit.get("upper"))
            q = by_kind[joint_kind(name)]
            assert lower <= q <= upper, (
                f"poses.{pose}.{joint_kind(name)} = {q} outside {name} [{lower}, {upper}]"
            )


def test_max_gains_cover_the_stand_and_damping_gains():
    assert 0 < PROFILE.stand_kp <= PROFILE.max_kp
    assert 0 <= PROFILE.stand_kd <= PROFILE.max_kd
    assert 0 < PROFILE.damping_kd <= PROFILE.max_kd


def test_the_profile_api():
    assert PROFILE.path == PROFILE_FILE
    assert PROFILE.motor_period_s == 1.0 / PROFILE.motor_hz
    # A pose expands over any joint order by kind.
    urdf_order = [f"{leg}_{kind}_joint" for leg in ("FL", "FR", "RL", "RR") for kind in KINDS]
    lying = PROFILE.poses["lying"]
    assert PROFILE.pose("lying", urdf_order) == [lying[k] for _ in range(4) for k in KINDS]
    with pytest.raises(ValueError, match="FR_knee_joint"):
        PROFILE.pose("nominal", ["FR_hip_joint", "FR_knee_joint"])
    with pytest.raises(KeyError, match="sitting"):
        PROFILE.pose("sitting", PROFILE.motor_order)
    with pytest.raises(TypeError):
        PROFILE.poses["nominal"]["hip"] = 1.0  # read-only


# --- the profile loader ---------------------------------------------------------------------------


def _profile_doc() -> dict:
    return yaml.safe_load(PROFILE_FILE.read_text())


def _set(path: str, value):
    def edit(doc: dict) -> None:
        *parents, last = path.split(".")
        for p in parents:
            doc = doc[p]
        if value is _DELETE:
            del doc[last]
        else:
            doc[last] = value

    return edit


_DELETE = object()


@pytest.mark.parametrize(
    "edit, named",
    [
        (lambda d: d["motor_order"].pop(), "motor_order"),
        (
            lambda d: d["motor_order"].__setitem__(1, d["motor_order"][0]),
            "FR_hip_joint listed more than once",
        ),
        (lambda d: d["motor_order"].__setitem__(2, "FR_knee_joint"), "FR_knee_joint"),
        (_set("foot_order", ["FR_foot", "FL_foot"]), "foot_order"),
        (_set("poses.nominal.calf", _DELETE), "poses.nominal.calf"),
        (_set("poses.nominal.knee", 0.1), "poses.nominal"),
        (_set("poses.lying", _DELETE), "poses.lying"),
        (_set("poses.lying.thigh", "1.2"), "poses.lying.thigh"),
        (_set("gains.stand.kp", -1.0), "gains.stand.kp"),
        (_set("gains.max.kd", True), "gains.max.kd"),
        (_set("gains.stand.kp", 500.0), "gains.stand.kp must be in (0, gains.max]"),
        (_set("gains.damping_kd", 0.0), "gains.damping_kd must be in (0, gains.max]"),
        (_set("rates.decision_hz", 60.0), "motor_hz must be a multiple of decision_hz"),
        (_set("gains.damping_kd", _DELETE), "gains.damping_kd"),
        (_set("rates.motor_hz", 0), "rates.motor_hz"),
        (_set("rates.decision_hz", float("nan")), "rates.decision_hz"),
        (_set("gain", {}), "unknown section"),
    ],
)
def test_the_profile_loader_rejects_a_bad_profile_naming_the_field(tmp_path, edit, named):
    doc = _profile_doc()
    edit(doc)
    f = tmp_path / "robot.yaml"
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match=re.escape(named)) as err:
        RobotProfile.load(f)
    assert str(f) in str(err.value)


def test_the_profile_loader_keeps_the_command_envelope_loadable(tmp_path):
    doc = _profile_doc()
    assert "command_envelope" in doc
    f = tmp_path / "robot.yaml"
    f.write_text(yaml.safe_dump(doc))
    assert RobotProfile.load(f) == PROFILE
    del doc["command_envelope"]
    f.write_text(yaml.safe_dump(doc))
    assert RobotProfile.load(f) == PROFILE


# --- topics ---------------------------------------------------------------------------------------


def test_the_topics_module():
    assert topics.TUTU_LOWSTATE.name == "/tutu/lowstate"
    assert topics.TUTU_LOWSTATE.dds_name == "rt/tutu/lowstate"
    assert topics.TUTU_LOWSTATE.msg_type().__ros_name__ == "abot_msgs/LowState"
    assert topics.ALL == topics.load(topics.TOPICS_FILE)
    raw = yaml.safe_load(topics.TOPICS_FILE.read_text())
    assert [t.key for t in topics.ALL] == [e["key"] for e in raw]  # the file's order
    for t in topics.ALL:
        assert getattr(topics, t.key.upper()) is t
        assert topics.by_name(t.name) is t
    with pytest.raises(KeyError, match="/no/such"):
        topics.by_name("/no/such")
    with pytest.raises(AttributeError, match="NO_SUCH"):
        _ = topics.NO_SUCH


def test_qos_presets_are_the_wire_qos_the_sim_always_used():
    reliable = Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100))
    volatile, latched = Policy.Durability.Volatile, Policy.Durability.TransientLocal
    best_effort = Policy.Reliability.BestEffort
    keep = Policy.History.KeepLast
    assert topics.dds_qos("default") == Qos(reliable, volatile, keep(10))
    assert topics.dds_qos("sensor") == Qos(best_effort, volatile, keep(1))
    assert topics.dds_qos("command") == Qos(reliable, volatile, keep(1))
    assert topics.dds_qos("latched") == Qos(reliable, latched, keep(1))
    with pytest.raises(ValueError, match="fast"):
        topics.dds_qos("fast")
    # The sim's topics: reliable keep-last-10 LowState/LowCmd (lockstep needs every sample), sensor-style
    # /clock and ground truth.
    assert topics.TUTU_LOWSTATE.qos == topics.TUTU_LOWCMD.qos == "default"
    assert topics.CLOCK.qos == topics.GROUND_TRUTH.qos == "sensor"


GOOD = {"key": "a", "name": "/a", "type": "std_msgs/Bool", "qos": "default", "foreign": False, "rate_hz": 10}


@pytest.mark.parametrize(
    "entries, named",
    [
        ([GOOD, {**GOOD, "name": "/b"}], "duplicate key 'a'"),
        ([GOOD, {**GOOD, "key": "b"}], "duplicate name '/a'"),
        ([{**GOOD, "qos": "fast"}], "unknown qos 'fast'"),
        ([{**GOOD, "name": "a"}], "name must be a ROS topic name"),
        ([{**GOOD, "type": "std_msgs/NoSuch"}], "std_msgs/NoSuch"),
        ([{**GOOD, "type": "Bool"}], "pkg/Name"),
        ([{**GOOD, "rate": 10}], "unknown field(s) 'rate'"),
        ([{k: v for k, v in GOOD.items() if k != "foreign"}], "missing field(s) foreign"),
        ([{**GOOD, "foreign": "yes"}], "foreign"),
        ([{**GOOD, "rate_hz": 0}], "rate_hz"),
        ([{**GOOD, "key": "All"}], "key"),
        ([{**GOOD, "key": "all"}], "key"),
        (GOOD, "list"),
    ],
)
def test_the_topics_loader_rejects_a_bad_entry_naming_it(tmp_path, entries, named):
    f = tmp_path / "topics.yaml"
    f.write_text(yaml.safe_dump(copy.deepcopy(entries)))
    with pytest.raises(ValueError, match=re.escape(named)) as err:
        topics.load(f)
    assert str(f) in str(err.value)


def test_the_topics_loader_reads_a_good_file(tmp_path):
    f = tmp_path / "topics.yaml"
    f.write_text(yaml.safe_dump([GOOD, {**GOOD, "key": "b", "name": "/b/c", "rate_hz": None}]))
    a, b = topics.load(f)
    assert a == topics.Topic("a", "/a", "std_msgs/Bool", "default", False, 10.0)
    assert b.rate_hz is None and b.dds_name == "rt/b/c"
