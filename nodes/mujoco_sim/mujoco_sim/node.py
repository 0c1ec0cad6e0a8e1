"""ROS 2 shell around ``Sim`` (an rclpy node, ``ros.py``): publishes /clock, /sim/ground_truth and
/tutu/lowstate each tick, subscribes /tutu/lowcmd, and paces ticks by lockstep (the sim is the
clock master) or wall clock.

Per tick the order is /clock, then /sim/ground_truth, then /tutu/lowstate, all stamped with the
tick's sim time, so a node that reacts to LowState already knows the time it belongs to.
"""

from __future__ import annotations

import ctypes
import logging
import os
import time

import numpy as np

import abot_msgs_py as msgs
from abot_msgs_py import shm, topics

from . import ros, unitree_go
from .grading import write_json
from .params import NodeParams
from .sim import PROFILE, TICK_S, Sim
from .terrain import goal_x

log = logging.getLogger("mujoco_sim")

# Names, types and QoS presets from msgs/topics.yaml. Lockstep needs every LowState and LowCmd
# delivered: /tutu/lowstate and /tutu/lowcmd are `default` (reliable, volatile, keep last 10);
# /clock and /sim/ground_truth are `sensor` (best effort, keep last 1: only the newest matters).
CLOCK, GROUND_TRUTH = topics.CLOCK, topics.GROUND_TRUTH
LOWSTATE, LOWCMD = topics.TUTU_LOWSTATE, topics.TUTU_LOWCMD
# As a Unitree Go2 (params.backend: go2): rt/lowstate and rt/lowcmd, reliable as well.
GO2_LOWSTATE, GO2_LOWCMD = topics.GO2_LOWSTATE, topics.GO2_LOWCMD
# With a person in the scene: the cameras' hand detections, and where the hand truly is.
HAND_LANDMARKS, SIM_HAND, SIM_HAND_CONTACT = topics.HAND_LANDMARKS, topics.SIM_HAND, topics.SIM_HAND_CONTACT
# With the LiDAR or grading: the scene's true heights, once (latched), for grading the robot's
# height map and for the evaluations' falls on raised terrain.
SIM_TERRAIN = topics.SIM_TERRAIN
# The soak's helping hand: set a robot that has tipped over back on its belly (Sim.right).
SIM_RIGHT = topics.SIM_RIGHT
PointStamped = SIM_HAND.msg_type()
WrenchStamped = SIM_HAND_CONTACT.msg_type()

Clock = CLOCK.msg_type()
Odometry = GROUND_TRUTH.msg_type()


class ScanPublisher:
    """The LiDAR's scans over iceoryx2 shared memory (``msgs/shm.yaml``'s ``lidar_scan``): each a
    slice of ``LidarPoint`` with a ``ScanHeader``, written straight into the shared sample."""

    def __init__(self, service: str, lidar) -> None:
        import iceoryx2 as iox2  # only a sim with a LiDAR needs shared memory

        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.service = service
        self.frame = lidar.lidar.link.encode()
        self.node = iox2.NodeBuilder.new().name(iox2.NodeName.new("mujoco_sim")).create(iox2.ServiceType.Ipc)
        port = (
            self.node.service_builder(iox2.ServiceName.new(service))
            .publish_subscribe(iox2.Slice[shm.LidarPoint])
            .user_header(shm.ScanHeader)
            .open_or_create()
        )
        self.publisher = (
            port.publisher_builder()
            .initial_max_slice_len(lidar.lidar.points_per_scan)
            .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)  # a bigger scan grows the segment
            .create()
        )
        self._port = port
        self.sent = 0
        log.info("LiDAR scans on iceoryx2 service %s", service)

    def send(self, scan) -> None:
        points = np.ascontiguousarray(scan.points, dtype=np.float32)
        sample = self.publisher.loan_slice_uninit(len(points))
        if len(points):
            ctypes.memmove(sample.payload().as_ptr(), points.ctypes.data, points.nbytes)
        header = sample.user_header().contents
        header.stamp_ns, header.seq, header.frame = scan.stamp_ns, scan.seq, self.frame
        sample.assume_init().send()
        self.sent += 1


class CommandAge:
    """How many ticks after the state it answers each command is applied, in real time: the
    control loop's latency as the robot feels it (the sim's take of commands included)."""

    def __init__(self) -> None:
        self.counts: dict[int, int] = {}
        self.total = 0

    def add(self, ticks: int) -> None:
        self.counts[ticks] = self.counts.get(ticks, 0) + 1
        self.total += 1

    def quantile(self, q: float) -> int | None:
        seen = 0
        for age in sorted(self.counts):
            seen += self.counts[age]
            if seen >= q * self.total:
                return age
        return None

    def summary(self) -> str:
        if not self.counts:
            return "no command applied"
        return (
            f"commands applied {self.quantile(0.5)} ticks after the state they answer (median; "
            f"p99 {self.quantile(0.99)}, max {max(self.counts)}, {self.total} commands)"
        )


class SimNode:
    def __init__(self, params: NodeParams, sim: Sim) -> None:
        self.p = params
        self.sim = sim
        self.stop = False
        self.lockstep_timeouts = 0
        self.overruns = 0
        self.command_age = CommandAge()
        self.malformed_cmds = 0
        self.refused_cmds = 0  # as a Go2: bad CRC, head, level or motor mode
        self.go2 = params.backend == "go2"
        ros.require_loopback()
        domain = int(os.environ.get("ROS_DOMAIN_ID") or 0)
        self.ros = ros.RosNode(params.name, params.namespace, domain, params.use_sim_time)
        self.ros.declare(params.given)
        self.w_clock = self.ros.writer(CLOCK)
        self.w_truth = self.ros.writer(GROUND_TRUTH)
        self.w_state = self.ros.writer(GO2_LOWSTATE if self.go2 else LOWSTATE)
        self.scans = (
            ScanPublisher(shm.LIDAR_SCAN.service(domain), sim.lidar) if sim.lidar is not None else None
        )
        if sim.truth is not None:
            self.w_terrain = self.ros.writer(SIM_TERRAIN)
            self.w_terrain.write(self._terrain())
        if sim.hand is not None:
            self.w_landmarks = self.ros.writer(HAND_LANDMARKS)
            self.w_hand = self.ros.writer(SIM_HAND)
            self.w_contact = self.ros.writer(SIM_HAND_CONTACT)
            self.detect_every = round((1.0 / params.person.detector.rate_hz) / TICK_S)
        cmd_topic = GO2_LOWCMD if self.go2 else LOWCMD
        self.cmd_type = cmd_topic.msg_type()
        self.r_cmd = self.ros.reader(cmd_topic)
        self.r_right = self.ros.reader(SIM_RIGHT)
        self.righted = 0

    # --- I/O --------------------------------------------------------------------------------------

    def publish(self, state) -> None:
        clock = Clock()
        clock.clock = state.header.stamp
        self.w_clock.write(clock)
        self.w_truth.write(self._odometry(state.header.stamp))
        if self.scans is not None:
            for scan in self.sim.take_scans():
                self.scans.send(scan)
        if not self._in_dropout(state.header.stamp):
            if self.go2:
                tick_ms = self._answer(state)
                self.w_state.write(unitree_go.state(state, tick_ms, PROFILE.foot_force_n_per_count))
            else:
                self.w_state.write(state)
        if self.sim.hand is not None:
            self._publish_hand(state.header.stamp)

    def _publish_hand(self, stamp) -> None:
        hand, t = self.sim.hand, self.sim.time_s
        truth = PointStamped()
        truth.header.stamp, truth.header.frame_id = stamp, "world"
        truth.point.x, truth.point.y, truth.point.z = (float(v) for v in hand.position())
        self.w_hand.write(truth)
        if (contact := hand.contact()) is not None:
            # While the person holds a paw: which (the frame) and the arm's force on it.
            report = WrenchStamped()
            report.header.stamp, report.header.frame_id = stamp, contact[0]
            f = report.wrench.force
            f.x, f.y, f.z = (float(v) for v in contact[1])
            self.w_contact.write(report)
        if self.sim.tick % self.detect_every == 0:
            hand.detect(t, stamp)
        for msg in hand.due(t):
            self.w_landmarks.write(msg)

    def _terrain(self):
        truth = self.sim.truth
        msg = SIM_TERRAIN.msg_type()()
        msg.header.frame_id = "world"
        msg.pose.position.x = truth.x0 + truth.nx * truth.resolution / 2
        msg.pose.position.y = truth.y0 + truth.ny * truth.resolution / 2
        msg.pose.orientation.w = 1.0
        msg.resolution, msg.size_x, msg.size_y = truth.resolution, truth.nx, truth.ny
        msg.elevation = [float(v) for v in truth.elevation.ravel()]
        msg.frames = 1
        return msg

    def _in_dropout(self, stamp) -> bool:
        """Inside the fault-injection window of ``lowstate_dropout``."""
        if not self.p.lowstate_dropout:
            return False
        t = stamp.sec + stamp.nanosec * 1e-9
        return self.p.lowstate_dropout[0] <= t < self.p.lowstate_dropout[1]

    def _odometry(self, stamp):
        gt = self.sim.ground_truth()
        odo = Odometry()
        odo.header.stamp, odo.header.frame_id, odo.child_frame_id = stamp, "world", "base"
        pose, twist = odo.pose.pose, odo.twist.twist
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in gt.pos)
        o = pose.orientation
        o.w, o.x, o.y, o.z = (float(v) for v in gt.quat_wxyz)
        twist.linear.x, twist.linear.y, twist.linear.z = (float(v) for v in gt.lin_vel_body)
        twist.angular.x, twist.angular.y, twist.angular.z = (float(v) for v in gt.ang_vel_body)
        return odo

    def _take_cmds(self) -> list:
        """Every LowCmd received so far. A malformed sample is logged, counted and skipped, one at
        a time, so it neither stops the node nor takes the good samples behind it down with it."""
        cmds = []
        for data in self.r_cmd.take():
            try:
                sample = msgs.decode(self.cmd_type, data)
            except ValueError as exc:
                self.malformed_cmds += 1
                log.warning("rejected a malformed LowCmd (%d so far): %s", self.malformed_cmds, exc)
                continue
            cmd = unitree_go.command(sample) if self.go2 else sample
            if isinstance(cmd, str):
                self.refused_cmds += 1
                if self.refused_cmds == 1 or self.refused_cmds % 100 == 0:
                    log.warning("refused a Go2 LowCmd (%d so far): %s", self.refused_cmds, cmd)
                continue
            cmds.append(cmd)
        return cmds

    def _step(self, cmd):
        """One tick; first, if asked on /sim/right, the robot is set back on its belly."""
        asked = []
        for data in self.r_right.take():
            try:
                asked.append(msgs.decode(SIM_RIGHT.msg_type(), data))
            except ValueError as exc:
                log.warning("rejected a malformed /sim/right: %s", exc)
        if asked:
            self.righted += 1
            log.info("righting the robot (%d so far): %s", self.righted, asked[-1].data[:200])
            self.sim.right()
        return self.sim.step_tick(cmd)

    def _answer(self, state) -> int:
        """What the command answering ``state`` carries: its ``seq`` (as a Go2: the tick in ms)."""
        if self.go2:
            stamp = state.header.stamp
            return stamp.sec * 1000 + stamp.nanosec // 1_000_000
        return state.seq

    def _answered_tick(self, cmd) -> int:
        """The tick of the state ``cmd`` answers (a Go2 command carries it in ms)."""
        return cmd.seq // round(TICK_S * 1000) if self.go2 else cmd.seq

    def _wait_cmd(self, seq: int, timeout_s: float):
        """The LowCmd answering LowState `seq`, or None after timeout_s. Others are stale: dropped."""
        deadline = time.monotonic() + timeout_s
        while not self.stop:
            for cmd in self._take_cmds():
                if cmd.seq == seq:
                    return cmd
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            # A short cap on the wait only bounds how late a stop signal is noticed.
            self.ros.spin(min(left, 0.2))
        return None

    def _wait_for_peer(self) -> None:
        """Before tick 0 in lockstep: wait until someone writes LowCmd and reads LowState, so the
        first LowState is not sent into the void (volatile QoS keeps nothing for late joiners)."""
        deadline = time.monotonic() + self.p.wait_for_peer_s
        while not self.stop and time.monotonic() < deadline:
            if self.r_cmd.writers() > 0 and self.w_state.readers() > 0:
                time.sleep(0.1)  # let the peer's side of the match settle too
                return
            time.sleep(0.01)
        if not self.stop:
            log.warning("no LowCmd peer after %.1f s; starting anyway", self.p.wait_for_peer_s)

    # --- loops ------------------------------------------------------------------------------------

    def _done(self) -> bool:
        limit = self.p.tick_limit()
        return self.stop or (limit is not None and self.sim.tick >= limit)

    def run_lockstep(self) -> None:
        self._wait_for_peer()
        state = self.sim.lowstate()
        self.publish(state)
        while not self._done():
            cmd = self._wait_cmd(self._answer(state), self.p.lockstep_timeout_s)
            if self.stop:
                break  # asked to stop while waiting: no extra tick without a command
            if cmd is None:
                self.lockstep_timeouts += 1
                log.warning(
                    "no LowCmd for seq %d within %.3f s; advancing with the previous command",
                    state.seq,
                    self.p.lockstep_timeout_s,
                )
            state = self._step(cmd)
            self.publish(state)

    def run_realtime(self) -> None:
        """Ticks on absolute deadlines (no drift); newest LowCmd wins. The sim's firmware watchdog
        (sim.cfg.watchdog_s) damps the motors when commands stop."""
        next_t = time.monotonic()
        self.publish(self.sim.lowstate())
        while not self._done():
            next_t += TICK_S
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -TICK_S:
                # More than a tick behind: count it and re-anchor rather than burst to catch up.
                self.overruns += 1
                next_t = time.monotonic()
            self.ros.drain()
            cmds = self._take_cmds()
            if cmds:
                self.command_age.add(self.sim.tick - self._answered_tick(cmds[-1]))
            self.publish(self._step(cmds[-1] if cmds else None))

    def _grading(self, final: bool) -> None:
        """The rollout's record for the terrain evaluation: the goal before tick 0, the totals at
        the end (grading.py)."""
        if self.p.grading_out is None or self.sim.grader is None:
            return
        record = {
            "scene": self.p.scene,
            "level": self.p.scene_level,
            "seed": self.p.scene_seed,
            "goal_x": goal_x(self.p.scene, self.p.scene_level),
            "final": final,
            "time_s": self.sim.time_s,
        }
        if final:
            record.update(self.sim.grader.summary())
        write_json(self.p.grading_out, record)

    def run(self) -> None:
        t0, tick0 = time.monotonic(), self.sim.tick
        self._grading(final=False)
        try:
            (self.run_lockstep if self.p.mode == "lockstep" else self.run_realtime)()
        finally:
            self.ros.close()
        self._grading(final=True)
        wall = time.monotonic() - t0
        ticks = self.sim.tick - tick0
        log.info(
            "stopped at tick %d: %.1f ticks/s (real-time factor %.2f), %d lockstep timeouts, %d overruns, "
            "%d rejected, %d refused (Go2 protocol) and %d malformed commands",
            self.sim.tick,
            ticks / wall if wall > 0 else 0.0,
            ticks * TICK_S / wall if wall > 0 else 0.0,
            self.lockstep_timeouts,
            self.overruns,
            self.sim.rejected_cmds,
            self.refused_cmds,
            self.malformed_cmds,
        )
        if self.p.mode != "lockstep":
            log.info("real time: %s", self.command_age.summary())
