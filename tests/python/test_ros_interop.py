"""The graph as a ROS 2 user's tools meet it: real ROS 2 Jazzy rclpy (Fast DDS) publishing standard
types with every writer QoS, a cyclonedds writer for our own types, and a nav stack that sends
nothing but /cmd_vel. Each test runs the graph on its own ROS_DOMAIN_ID, on loopback.

.venv/bin/python -m pytest tests/python/test_ros_interop.py -s   # -s prints the measured figures
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET

import pytest
import yaml
from cyclonedds.core import Policy
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from std_msgs.msg import Bool, String

from graph_clients import QOS_MATRIX, ROOT, Graph, OurTypes, RosClient, cyclone_qos, msgs, rclpy_qos, topics

# The graph's topics this test meets (msgs/topics.yaml).
BRIDGE_STATUS = topics.BRIDGE_STATUS.name
BEHAVIOR_COMMAND = topics.BEHAVIOR_COMMAND.name
BEHAVIOR_STATE = topics.BEHAVIOR_STATE.name
CMD_VEL = topics.CMD_VEL.name
GOAL_POSE = topics.GOAL_POSE.name
LOCOMOTION_STATUS = topics.LOCOMOTION_STATUS.name
MOTION_REQUEST = topics.MOTION_REQUEST.name
TRACKING_STATUS = topics.TRACKING_STATUS.name
IK_REQUEST = topics.IK_REQUEST.name
IK_STATUS = topics.IK_STATUS.name
BEHAVIOR_REFERENCE = topics.BEHAVIOR_REFERENCE.name
ESTOP = topics.ESTOP.name
GROUND_TRUTH = topics.GROUND_TRUTH.name

DEMO = "launch_configs/sim.yaml"  # realtime, every node
LOCKSTEP_WALK = "launch_configs/sim_walk.yaml"
STAMPED = {"behavior_arbiter": {"cmd_vel_stamped": True}, "perceptive_locomotion": {"cmd_vel_stamped": True}}
BRIDGE_PERIOD_MS = 1000.0 / topics.TUTU_LOWCMD.rate_hz  # the motor loop's 200 Hz (report §4.2)


@pytest.fixture
def demo(ros_domain):
    with Graph(DEMO, ros_domain) as graph:
        ours = OurTypes(ros_domain)
        ros = None
        try:
            ours.wait_for(lambda o: o.get(BEHAVIOR_STATE) and o.get(BRIDGE_STATUS), 60, "the graph")
            # The ROS 2 user's tool joins the running graph, as a `ros2 ...` command does. Started
            # before the graph's participants, rclpy now and then never learnt of some of them
            # (docs/ARCHITECTURE.md, "rclpy before the graph").
            ros = RosClient(ros_domain)
            yield graph, ours, ros
        finally:
            if ros is not None:
                ros.close()
            ours.close()


def stats(ours: OurTypes, node_status: str, topic: str):
    s = ours.input_stats(node_status, topic)
    return (s.received, s.rejected, s.writers, s.incompatible_writers) if s else (0, 0, 0, 0)


def wait_matched(
    ours: OurTypes, node_status: str, topic: str, writers_before: int, writer=None, readers: int = 1
) -> None:
    """Until the node's reader matched a new writer and, given the writer (rclpy's or cyclonedds'),
    until that writer has matched at least `readers` readers with no more coming for 100 ms: both
    sides of discovery, as `ros2 topic pub` waits for matching subscriptions before it publishes
    (a volatile sample sent before the writer knows a reader never reaches it)."""
    ours.wait_for(lambda o: stats(o, node_status, topic)[2] > writers_before, 10, f"{topic} writer matched")
    if writer is None:
        time.sleep(0.3)
        return

    def matched() -> int:
        if hasattr(writer, "get_subscription_count"):
            return writer.get_subscription_count()
        return writer.get_publication_matched_status().current_count

    count, since, deadline = matched(), time.monotonic(), time.monotonic() + 10
    while count < readers or time.monotonic() - since < 0.1:
        assert time.monotonic() < deadline, f"the {topic} writer matched {count} of {readers} readers in 10 s"
        time.sleep(0.01)
        if (now := matched()) != count:
            count, since = now, time.monotonic()


def stand(ours: OurTypes) -> None:
    cmd = ours.writer("abot_msgs/BehaviorCommand", BEHAVIOR_COMMAND, cyclone_qos("reliable", "volatile"))
    readers = matching_readers(BEHAVIOR_COMMAND, "reliable", "volatile")
    wait_matched(ours, BEHAVIOR_STATE, BEHAVIOR_COMMAND, 0, cmd, readers)
    ours.command(cmd, "stand")
    ours.wait_for(lambda o: o.get(BEHAVIOR_STATE).state == "stand", 20, "state `stand`")


# The topics the graph takes from outside and the status topics of the nodes that subscribe them.
FOREIGN_INPUTS = {
    ESTOP: [BRIDGE_STATUS, BEHAVIOR_STATE],
    CMD_VEL: [LOCOMOTION_STATUS, BEHAVIOR_STATE],
    GOAL_POSE: [BEHAVIOR_STATE],
    BEHAVIOR_COMMAND: [BEHAVIOR_STATE, BRIDGE_STATUS],
    MOTION_REQUEST: [TRACKING_STATUS],
    IK_REQUEST: [IK_STATUS],
    BEHAVIOR_REFERENCE: [BEHAVIOR_STATE],
}


def matching_readers(topic: str, reliability: str, durability: str) -> int:
    """How many of the graph's readers a writer of this QoS on a foreign `topic` matches: each
    subscribing node reads it with a reliable and a best-effort volatile reader, and a latched
    topic (/estop) with a transient-local one too (`Subscription::on`). A best-effort writer
    matches only the best-effort reader; a volatile one not the transient-local reader."""
    if reliability == "best_effort":
        per_node = 1
    else:
        per_node = 3 if topic == ESTOP and durability == "transient_local" else 2
    return per_node * len(FOREIGN_INPUTS[topic])


def publish_once(ros: RosClient, ours: OurTypes, topic: str, reliability: str, durability: str) -> None:
    """One harmless sample on `topic` from a new writer of the given QoS, once every subscribing node
    matched it: standard types from rclpy, ours from cyclonedds."""
    statuses = FOREIGN_INPUTS[topic]
    before = {s: stats(ours, s, topic)[2] for s in statuses}
    if topic in (ESTOP, CMD_VEL, GOAL_POSE):
        sample = {ESTOP: Bool, CMD_VEL: Twist, GOAL_POSE: PoseStamped}[topic]()
        if topic == ESTOP:
            sample.data = True
        elif topic == CMD_VEL:
            sample.linear.x = 0.3
        else:
            sample.header.frame_id = "base_link"
            sample.pose.position.x = 1.0
        writer = ros.publisher(type(sample), topic, rclpy_qos(reliability, durability))
        send = writer.publish
    else:
        if topic == BEHAVIOR_COMMAND:
            sample = msgs.get("abot_msgs/BehaviorCommand")(skill="damp")
        elif topic == IK_REQUEST:
            # A hand in front of the right paw: ik_reference answers with a reference.
            sample = msgs.get("abot_msgs/HandTarget")(valid=True, confidence=1.0)
            sample.header.frame_id = "base_link"
            sample.position.x, sample.position.y, sample.position.z = 0.36, -0.12, -0.05
        elif topic == BEHAVIOR_REFERENCE:
            # No frames: the arbiter counts it and refuses it.
            sample = msgs.get("abot_msgs/MotionReference")(name="probe")
        else:
            sample = msgs.get("abot_msgs/MotionReference")(name="bow")
        writer = ours.writer(type(sample).__ros_name__, topic, cyclone_qos(reliability, durability))
        send = writer.write
    for s in statuses:
        wait_matched(ours, s, topic, before[s], writer, matching_readers(topic, reliability, durability))
    send(sample)
    ours.keep.append(writer)


def reset_estop(ours: OurTypes) -> None:
    writers = stats(ours, BRIDGE_STATUS, BEHAVIOR_COMMAND)[2]
    reset = ours.writer("abot_msgs/BehaviorCommand", BEHAVIOR_COMMAND, cyclone_qos("reliable", "volatile"))
    readers = matching_readers(BEHAVIOR_COMMAND, "reliable", "volatile")
    wait_matched(ours, BRIDGE_STATUS, BEHAVIOR_COMMAND, writers, reset, readers)
    ours.command(reset, "estop_reset")
    ours.wait_for(lambda o: not o.get(BRIDGE_STATUS).estop_latched, 5, "the e-stop reset")
    ours.wait_for(lambda o: o.get(BEHAVIOR_STATE).state == "passive", 5, "the arbiter back in `passive`")


def acted(ours: OurTypes, topic: str, answered_before: int) -> str:
    """What the graph did with the sample, or a failed wait."""
    if topic == ESTOP:
        bridge = ours.wait_for(
            lambda o: (b := o.get(BRIDGE_STATUS)).estop_latched and b.watchdog == 2 and b,
            5,
            "damping",
        )
        ours.wait_for(lambda o: o.get(BEHAVIOR_STATE).state == "estop", 5, "the arbiter in `estop`")
        reset_estop(ours)
        return f"damping, {bridge.estop_latency_ms:.2f} ms after sending"
    if topic in (BEHAVIOR_COMMAND, GOAL_POSE):
        state = ours.wait_for(
            lambda o: (st := o.get(BEHAVIOR_STATE)).commands_received > answered_before and st,
            5,
            "an answer",
        )
        return f"answered: {state.reason}"
    return f"counted by {', '.join(FOREIGN_INPUTS[topic])}"


def test_every_foreign_input_is_received_from_every_writer_qos(demo):
    """For each topic the graph takes from outside, a writer of each of {reliable, best effort} x
    {volatile, transient local} publishes; every subscribing node counts it as received in its
    status, and the node acts: the e-stop damps, commands and goals are answered on
    /behavior/state. A writer no reader can match is reported, not ignored."""
    graph, ours, ros = demo

    # What `ros2 topic info -v /estop` shows a ROS 2 user: the bridge and the arbiter each read it
    # with a reliable and a best-effort reader, both volatile, and a latched one (reliable,
    # transient local: a node that joins late gets an operator's held e-stop) (rclpy names their
    # node `_CREATED_BY_BARE_DDS_APP_`: it does not match our readers to ros_discovery_info).
    # rclpy's graph cache learns of remote readers by discovery: seconds on a busy 2-core host.
    def qos_kinds(readers) -> list[tuple[str, str]]:
        return sorted((i.qos_profile.reliability.name, i.qos_profile.durability.name) for i in readers)

    readers = ours.wait_for(
        lambda o: len(infos := ros.node.get_subscriptions_info_by_topic(ESTOP)) >= 6 and infos,
        30,
        "6 /estop readers",
        lambda: (
            f"rclpy sees {qos_kinds(ros.node.get_subscriptions_info_by_topic(ESTOP))}; "
            f"its nodes: {ros.node.get_node_names_and_namespaces()}"
        ),
    )
    kinds = qos_kinds(readers)
    assert kinds == sorted(
        [("BEST_EFFORT", "VOLATILE"), ("RELIABLE", "TRANSIENT_LOCAL"), ("RELIABLE", "VOLATILE")] * 2
    ), kinds
    rows = []
    for topic, statuses in FOREIGN_INPUTS.items():
        for reliability, durability in QOS_MATRIX:
            received = {s: stats(ours, s, topic)[0] for s in statuses}
            answered = ours.get(BEHAVIOR_STATE).commands_received
            publish_once(ros, ours, topic, reliability, durability)
            for s in statuses:
                ours.wait_for(
                    lambda o, s=s, t=topic, n=received[s]: stats(o, s, t)[0] > n, 5, f"{s}: a {topic} sample"
                )
            rows.append(f"{topic:24} {reliability:12} {durability:16} {acted(ours, topic, answered)}")

    # A writer that no reader can match (it offers a latency budget; ours request none) is reported
    # once, by name, and counted.
    budget = cyclone_qos("reliable", "volatile", 10, Policy.LatencyBudget(duration(milliseconds=100)))
    ours.keep.append(ours.writer("abot_msgs/BehaviorCommand", BEHAVIOR_COMMAND, budget))
    ours.wait_for(
        lambda o: stats(o, BEHAVIOR_STATE, BEHAVIOR_COMMAND)[3] >= 1,
        10,
        "the incompatible writer reported",
    )
    time.sleep(1.0)
    lines = [line for line in graph.log("/behavior/command: writer") if "incompatible" in line]
    print("\n".join(["", *rows, *lines]))
    assert len([line for line in lines if "behavior_arbiter" in line]) == 1, lines
    assert "LatencyBudget" in lines[0]


def test_estop_from_a_default_qos_publisher_damps_within_one_bridge_tick(demo):
    """`ros2 topic pub /estop std_msgs/Bool "data: true"` (reliable, volatile): the standing robot's
    motors damp at the first bridge tick after the sample arrives."""
    graph, ours, ros = demo
    stand(ours)
    pub = ros.publisher(Bool, ESTOP, rclpy_qos("reliable", "volatile"))
    wait_matched(ours, BRIDGE_STATUS, ESTOP, 0, pub, matching_readers(ESTOP, "reliable", "volatile"))
    pub.publish(Bool(data=True))
    bridge = ours.wait_for(lambda o: (b := o.get(BRIDGE_STATUS)).estop_latched and b, 5, "the e-stop latched")
    latency = bridge.estop_latency_ms
    ours.wait_for(lambda o: o.get(BEHAVIOR_STATE).state == "estop", 5, "arbiter in `estop`")
    print(
        f"\ne-stop from rclpy (reliable, volatile): damping sent {latency:.2f} ms after the sample was sent"
    )
    # From sending: the DDS hop, then at most one bridge tick to the damping command; the bound
    # leaves one more tick for this 2-core VM's scheduling (p99 jitter ~1.9 ms) under a busy CI.
    assert latency <= 2 * BRIDGE_PERIOD_MS, latency


def test_a_flood_of_bad_samples_is_counted_and_logged_once_per_writer(demo):
    """1,000 NaN velocities from one writer: the runner and the arbiter each log the first with its
    writer, then a summary; every one is counted in their status; the robot stays put."""
    graph, ours, ros = demo
    pub = ros.publisher(Twist, CMD_VEL, rclpy_qos("reliable", "volatile", depth=100))
    wait_matched(ours, LOCOMOTION_STATUS, CMD_VEL, 0)
    wait_matched(ours, BEHAVIOR_STATE, CMD_VEL, 0, pub, matching_readers(CMD_VEL, "reliable", "volatile"))
    bad = Twist()
    bad.linear.x = math.nan
    for k in range(1000):
        pub.publish(bad)
        if k % 5 == 4:
            time.sleep(0.02)
    for status in (LOCOMOTION_STATUS, BEHAVIOR_STATE):
        ours.wait_for(
            lambda o, s=status: stats(o, s, CMD_VEL)[1] >= 1000, 20, f"{status} to count 1000 rejections"
        )
    # The summary comes at most every 10 s after the first line.
    ours.wait_for(
        lambda o: len([x for x in graph.log("more samples rejected") if "/cmd_vel: " in x]) >= 2,
        15,
        "a summary per node",
    )
    firsts = graph.log("/cmd_vel: rejected a sample from writer")
    summaries = [line for line in graph.log("more samples rejected") if "/cmd_vel: " in line]
    print("", *firsts, *summaries, sep="\n")
    for node in ("perceptive_locomotion", "behavior_arbiter"):
        assert len([line for line in firsts if node in line]) == 1, firsts
        assert 1 <= len([line for line in summaries if node in line]) <= 2, summaries
    for status in (LOCOMOTION_STATUS, BEHAVIOR_STATE):
        received, rejected, _, _ = stats(ours, status, CMD_VEL)
        assert (received, rejected) == (1000, 1000), (status, received, rejected)
    assert ours.get(BEHAVIOR_STATE).state == "passive"


class GroundTruth:
    """/sim/ground_truth through rclpy (sensor-data QoS, as the sim publishes it)."""

    def __init__(self, ros: RosClient) -> None:
        self.samples: list[tuple[float, float, float, float]] = []  # (t, x, y, tilt deg)
        ros.subscribe(Odometry, GROUND_TRUTH, rclpy_qos("best_effort", "volatile", 1), self._on)

    def _on(self, m: Odometry) -> None:
        q = m.pose.pose.orientation
        up_z = 1.0 - 2.0 * (q.x * q.x + q.y * q.y)
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, up_z))))
        t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        self.samples.append((t, m.pose.pose.position.x, m.pose.pose.position.y, tilt))

    def newest(self):
        return self.samples[-1] if self.samples else None


def drive_two_metres_with_cmd_vel_only(ros_domain: int, stamped: bool) -> None:
    params = STAMPED if stamped else None
    with Graph(LOCKSTEP_WALK, ros_domain, params=params) as graph:
        ours = OurTypes(ros_domain)
        ros = None
        try:
            ours.wait_for(lambda o: o.get(BEHAVIOR_STATE), 60, "the graph")
            # The nav stack joins the running graph (see the `demo` fixture).
            ros = RosClient(ros_domain, "nav_stack")
            truth = GroundTruth(ros)
            ours.wait_for(lambda o: truth.newest(), 30, "ground truth")
            stand(ours)
            pub = ros.publisher(
                TwistStamped if stamped else Twist, CMD_VEL, rclpy_qos("reliable", "volatile")
            )
            # Both readers: the arbiter's (which starts the walk) and the runner's (which walks).
            # Discovery by the rclpy writer took over 10 s on a busy host once, and the sim clock
            # does not wait for it.
            for status in (BEHAVIOR_STATE, LOCOMOTION_STATUS):
                wait_matched(ours, status, CMD_VEL, 0, pub, matching_readers(CMD_VEL, "reliable", "volatile"))
            t0, x0, y0, _ = truth.newest()
            next_send, last_sent = t0, t0
            # Like a local planner: 0.5 m/s every 50 ms (of sim time: the sim is the clock master).
            while True:
                t, x, y, _ = truth.newest()
                if math.hypot(x - x0, y - y0) >= 2.0:
                    break
                if t - t0 >= 15.0:
                    state, status = ours.get(BEHAVIOR_STATE), ours.get(LOCOMOTION_STATUS)
                    raise AssertionError(
                        f"only {math.hypot(x - x0, y - y0):.2f} m in {t - t0:.1f} s; arbiter "
                        f"`{state.state}` ({state.reason}); runner active {status.active}, gait "
                        f"{status.gait}, command source {status.command_source}, /cmd_vel "
                        f"received {status.cmd_vel_received}\n" + "\n".join(graph.log("")[-40:])
                    )
                if t >= next_send:
                    twist = Twist()
                    twist.linear.x = 0.5
                    if stamped:
                        msg = TwistStamped()
                        msg.header.frame_id = "base_link"
                        msg.twist = twist
                        pub.publish(msg)
                    else:
                        pub.publish(twist)
                    next_send, last_sent = t + 0.05, t
                time.sleep(0.001)
            state = ours.get(BEHAVIOR_STATE)
            entered = [line for line in graph.log("-> locomotion") if "cmd_vel" in line]
            # Commands stop: the robot must come to rest and stay upright.
            ours.wait_for(lambda o: truth.newest()[0] > last_sent + 2.0, 30, "2 s of sim time")
            window = [s for s in truth.samples if s[0] >= last_sent + 1.5]
            moved = math.hypot(window[-1][1] - window[0][1], window[-1][2] - window[0][2])
            speed = moved / max(window[-1][0] - window[0][0], 1e-6)
            tilt = max(s[3] for s in truth.samples if s[0] >= t0)
            walked = math.hypot(truth.samples[-1][1] - x0, truth.samples[-1][2] - y0)
            print(
                f"\n/cmd_vel{' (TwistStamped)' if stamped else ''} only: {walked:.2f} m walked, "
                f"{speed:.3f} m/s 1.5 s after the last command, worst tilt {tilt:.1f} deg; {entered[:1]}"
            )
            assert entered, "the arbiter never entered locomotion on /cmd_vel"
            assert state.state == "locomotion", state.state
            assert speed < 0.05, speed
            assert tilt < 20.0, tilt
        finally:
            if ros is not None:
                ros.close()
            ours.close()


def test_a_nav_stack_walks_the_robot_with_cmd_vel_alone(ros_domain):
    drive_two_metres_with_cmd_vel_only(ros_domain, stamped=False)


def test_a_nav_stack_walks_the_robot_with_twist_stamped(ros_domain):
    drive_two_metres_with_cmd_vel_only(ros_domain, stamped=True)


def _urdf_fixed_joints() -> dict[str, tuple[str, tuple[float, ...], tuple[float, ...]]]:
    """child -> (parent, xyz, quaternion wxyz) for every fixed joint of the URDF (ROS's rpy:
    R = Rz(yaw) Ry(pitch) Rx(roll))."""
    joints = {}
    for joint in ET.parse(ROOT / "urdf" / "tutu.urdf").getroot().iter("joint"):
        if joint.get("type") != "fixed":
            continue
        origin = joint.find("origin")
        xyz = tuple(float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split())
        r, p, y = (
            float(v) / 2 for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()
        )
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        q = (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
        joints[joint.find("child").get("link")] = (joint.find("parent").get("link"), xyz, q)
    return joints


def test_tf_and_the_robot_description_give_rviz_and_nav2_the_robot(demo):
    """What RViz and Nav2 need of the demo graph, read as they read it: `/robot_description` (latched)
    is urdf/tutu.urdf; `/tf_static` (latched) holds base_link -> base and every fixed joint of the
    URDF (IMU, LiDAR, cameras, feet) exactly; `/tf` carries odom -> base_link with the very pose and
    stamp of `/odom`, whose frames agree (REP 105)."""
    graph, ours, ros = demo
    latched = cyclone_qos("reliable", "transient_local", 1)
    tf_type = msgs.get("tf2_msgs/TFMessage")
    static_reader = DataReader(ours.dp, Topic(ours.dp, topics.TF_STATIC.dds_name, tf_type), qos=latched)
    tf_reader = DataReader(
        ours.dp, Topic(ours.dp, topics.TF.dds_name, tf_type), qos=cyclone_qos("reliable", "volatile")
    )
    description, odoms = [], []
    ros.subscribe(
        String, topics.ROBOT_DESCRIPTION.name, rclpy_qos("reliable", "transient_local", 1), description.append
    )
    ros.subscribe(Odometry, topics.ODOM.name, rclpy_qos("reliable", "volatile"), odoms.append)

    statics = ours.wait_for(lambda o: static_reader.take(N=10), 20, "/tf_static")
    assert len(statics) == 1, "one latched message, as tf2's static broadcaster sends"
    published = {t.child_frame_id: t for t in statics[0].transforms}
    expected = {"base": ("base_link", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)), **_urdf_fixed_joints()}
    assert set(published) == set(expected), sorted(published)
    for child, (parent, xyz, q) in expected.items():
        t = published[child]
        got_q = (
            t.transform.rotation.w,
            t.transform.rotation.x,
            t.transform.rotation.y,
            t.transform.rotation.z,
        )
        got_xyz = (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z)
        assert t.header.frame_id == parent, (child, t.header.frame_id)
        assert max(abs(a - b) for a, b in zip(got_xyz, xyz, strict=True)) < 1e-9, (child, got_xyz, xyz)
        assert abs(abs(sum(a * b for a, b in zip(got_q, q, strict=True))) - 1.0) < 1e-9, (child, got_q, q)
    for sensor in ("imu", "lidar", "camera_front", "camera_left", "camera_right"):
        assert published[sensor].header.frame_id == "base", f"{sensor} hangs from the trunk"

    ours.wait_for(lambda o: description, 20, "/robot_description")
    assert description[0].data == (ROOT / "urdf" / "tutu.urdf").read_text()

    # /tf's odom -> base_link is /odom's pose, sample for sample (same stamp, same numbers).
    transforms: list = []
    ours.wait_for(lambda o: transforms.extend(tf_reader.take(N=100)) or len(transforms) >= 20, 20, "/tf")
    by_stamp = {}
    for message in transforms:
        (t,) = message.transforms
        assert (t.header.frame_id, t.child_frame_id) == ("odom", "base_link")
        by_stamp[(t.header.stamp.sec, t.header.stamp.nanosec)] = t.transform
    ours.wait_for(
        lambda o: any((m.header.stamp.sec, m.header.stamp.nanosec) in by_stamp for m in odoms), 10, "/odom"
    )
    matched = 0
    for odom in list(odoms):
        transform = by_stamp.get((odom.header.stamp.sec, odom.header.stamp.nanosec))
        assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
        if transform is None:
            continue
        p, o = odom.pose.pose.position, odom.pose.pose.orientation
        tr, r = transform.translation, transform.rotation
        assert max(abs(p.x - tr.x), abs(p.y - tr.y), abs(p.z - tr.z)) < 1e-9
        assert max(abs(o.w - r.w), abs(o.x - r.x), abs(o.y - r.y), abs(o.z - r.z)) < 1e-9
        matched += 1
    print(f"\n/tf_static: {len(published)} frames; /tf and /odom agree on {matched} samples")
    assert matched >= 1


# What each Rust node of the demo declares, as `ros2 node info` would list it.
NODE_ENDPOINTS = {
    "motor_bridge": (
        {
            "/tutu/lowcmd",
            "/motor_bridge/lowstate",
            "/joint_states",
            "/motor_bridge/status",
            "/tf_static",
            "/robot_description",
        },
        {"/tutu/lowstate", "/arbiter/command", "/estop", "/behavior/command"},
    ),
    "behavior_arbiter": (
        {"/arbiter/command", "/behavior/state", "/behavior/cmd_vel", "/motion_tracker/request"},
        {
            "/motor_bridge/lowstate",
            "/behavior/command",
            "/estop",
            "/cmd_vel",
            "/goal_pose",
            "/odom",
            "/tf",
            "/tf_static",
            "/behavior/reference",
        },
    ),
    "perceptive_locomotion": (
        {"/joint_targets/locomotion", "/odom", "/tf", "/locomotion/status"},
        {"/motor_bridge/lowstate", "/cmd_vel", "/behavior/cmd_vel", "/behavior/state"},
    ),
    "motion_tracker": (
        {"/joint_targets/tracking", "/motion_tracker/status"},
        {"/motor_bridge/lowstate", "/behavior/state", "/motion_tracker/request"},
    ),
    "ik_reference": ({"/behavior/reference", "/ik_reference/status"}, {"/ik_reference/request"}),
    # The sim is an rclpy node too (nodes/mujoco_sim/mujoco_sim/ros.py).
    "mujoco_sim": ({"/clock", "/sim/ground_truth", "/tutu/lowstate"}, {"/tutu/lowcmd", "/sim/right"}),
}


def test_rclpy_lists_every_node_of_the_demo_the_sim_included_with_its_endpoints(demo):
    """A ROS 2 user's graph introspection (rclpy's, what `ros2 node list` / `ros2 node info` use):
    every node of the demo, the Rust nodes and the rclpy sim, is announced on ros_discovery_info
    with its publishers and subscriptions."""
    graph, ours, ros = demo

    def names() -> set[str]:
        return {n for n, _ in ros.node.get_node_names_and_namespaces()}

    def endpoints(node: str) -> tuple[set[str], set[str]]:
        pubs = {t for t, _ in ros.node.get_publisher_names_and_types_by_node(node, "/")}
        subs = {t for t, _ in ros.node.get_subscriber_names_and_types_by_node(node, "/")}
        return pubs, subs

    def complete() -> bool:
        if not NODE_ENDPOINTS.keys() <= names():
            return False
        for node, (publishes, subscribes) in NODE_ENDPOINTS.items():
            pubs, subs = endpoints(node)
            if not (publishes <= pubs and subscribes <= subs):
                return False
        return True

    # Discovery is eventually consistent: a node is listed from its ros_discovery_info, each
    # endpoint once its own announcement has been matched too.
    ours.wait_for(
        lambda o: complete(),
        30,
        "every node in rclpy's node listing with its endpoints",
        lambda: f"rclpy lists {sorted(names())}: " + "; ".join(f"{n} {endpoints(n)}" for n in NODE_ENDPOINTS),
    )
    listed = names()
    print(f"\nrclpy lists {sorted(listed)}")


def ros_parameter_value(value):
    """A ROS 2 ParameterValue (rcl_interfaces/msg) as a plain Python value (None: not set)."""
    field = {
        ParameterType.PARAMETER_NOT_SET: None,
        ParameterType.PARAMETER_BOOL: "bool_value",
        ParameterType.PARAMETER_INTEGER: "integer_value",
        ParameterType.PARAMETER_DOUBLE: "double_value",
        ParameterType.PARAMETER_STRING: "string_value",
        ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
        ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
        ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
        ParameterType.PARAMETER_STRING_ARRAY: "string_array_value",
    }[value.type]
    if field is None:
        return None
    got = getattr(value, field)
    return list(got) if "array" in field else got


class ServiceCaller:
    """A ROS 2 service client of the foreign node, as `ros2 param` makes one."""

    def __init__(self, ros: RosClient, service_type, name: str, timeout: float = 10.0) -> None:
        self.ros, self.name, self.timeout = ros, name, timeout
        self.client = ros.node.create_client(service_type, name)
        if not self.client.wait_for_service(timeout_sec=timeout):
            services = sorted(n for n, _ in ros.node.get_service_names_and_types())
            raise AssertionError(f"no {name} service within {timeout} s; rclpy sees {services}")

    def __call__(self, request):
        """The response and the seconds it took."""
        start = time.monotonic()
        future = self.client.call_async(request)
        while not future.done():
            if time.monotonic() > start + self.timeout:
                future.cancel()
                raise AssertionError(f"no answer from {self.name} within {self.timeout} s")
            time.sleep(0.002)
        return future.result(), time.monotonic() - start

    def close(self) -> None:
        self.ros.node.destroy_client(self.client)


# Names per GetParameters request: a reply above ~1.4 kB (about 25 values) reaches no rclpy client
# (RustDDS sends it as DATA_FRAG; docs/ARCHITECTURE.md, "Parameters").
GET_BATCH = 8


def test_ros2_param_lists_and_gets_each_node_parameters_and_set_is_refused(demo):
    """`ros2 param list/get/set` against every node of the demo, the sim included (rclpy's service
    clients, the calls `ros2 param` makes): each lists its declared parameters and `use_sim_time`,
    every given one of the launch config reads back as given, and a set is refused with the reason
    (our nodes read their parameters once, at start)."""
    graph, ours, ros = demo
    spec = yaml.safe_load((ROOT / DEMO).read_text())
    given = {n["name"]: n.get("params") or {} for n in spec["nodes"] if n["name"] in NODE_ENDPOINTS}
    assert given.keys() == NODE_ENDPOINTS.keys()
    rows = []
    for node, params in given.items():
        callers = {}
        try:
            for kind, name in (
                (ListParameters, "list_parameters"),
                (GetParameters, "get_parameters"),
                (SetParameters, "set_parameters"),
            ):
                callers[kind] = ServiceCaller(ros, kind, f"/{node}/{name}")
            listed, _ = callers[ListParameters](ListParameters.Request())
            names = sorted(listed.result.names)
            assert "use_sim_time" in names and set(params) <= set(names), f"{node} lists {names}"
            got, raw, times = {}, {}, []
            for k in range(0, len(names), GET_BATCH):
                asked = names[k : k + GET_BATCH]
                values, seconds = callers[GetParameters](GetParameters.Request(names=asked))
                raw.update(zip(asked, values.values, strict=True))
                times.append(seconds)
            got = {name: ros_parameter_value(value) for name, value in raw.items()}
            assert got["use_sim_time"] is spec["use_sim_time"], got
            for name, value in params.items():
                assert got[name] == value, f"{node}: {name} = {got[name]!r}, the launch config: {value!r}"
            # Its own value back, to one of ours and to ROS's `use_sim_time`: refused all the same.
            for name in (names[0], "use_sim_time"):
                request = SetParameters.Request(parameters=[Parameter(name=name, value=raw[name])])
                answer, _ = callers[SetParameters](request)
                (result,) = answer.results
                assert not result.successful and "read once at start" in result.reason, (name, result)
                after, _ = callers[GetParameters](GetParameters.Request(names=[name]))
                assert ros_parameter_value(after.values[0]) == got[name], (name, "changed by a refused set")
        finally:
            for caller in callers.values():
                caller.close()
        ms = f"{min(times) * 1e3:.1f}-{max(times) * 1e3:.1f} ms"
        rows.append(f"{node:22} {len(names):3} parameters, {len(times)} gets of up to {GET_BATCH}: {ms}")
    print("\n" + "\n".join(rows))
