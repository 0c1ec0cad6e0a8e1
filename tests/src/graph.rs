//! Running a launch config as a test fixture, and an observer node that watches and pokes it the
//! way a user's tools would: only through topics.

use abot_msgs::topics;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

use abot_msgs::abot_msgs::msg::{
    BehaviorCommand, BehaviorState, BridgeStatus, IkStatus, JointTargets, LocomotionStatus, LowCmd, LowState,
    TrackingStatus,
};
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::std_msgs::msg::Bool;
use abot_runtime::dds::create_node;
use abot_runtime::time::{to_ros_time, Nanos};
use abot_runtime::{qos, Publisher, Subscription};
use ros2_client::qos::History;

use crate::{loopback_context, root, DomainLease};

/// A graph started with `abot launch`, stopped (SIGINT) when dropped.
pub struct GraphRun {
    pub run_dir: std::path::PathBuf,
    child: Child,
    lines: Receiver<String>,
    pub output: Vec<String>,
    pub lease: DomainLease,
}

pub fn abot_binary() -> std::path::PathBuf {
    let path = root().join("target/release/abot");
    assert!(path.exists(), "{} is missing: run `cargo build --release` first", path.display());
    path
}

impl GraphRun {
    /// `abot launch CONFIG` with the workspace's release build of `abot`.
    pub fn start(config: &str) -> GraphRun {
        GraphRun::start_with(&abot_binary(), config, &[])
    }

    /// `abot launch CONFIG --record`: the graph recorded into `<run_dir>/bag`.
    pub fn start_recorded(config: &str) -> GraphRun {
        GraphRun::start_with(&abot_binary(), config, &["--record"])
    }

    /// Like [`GraphRun::start_recorded`], recording only topics matching `include`.
    pub fn start_recorded_with(config: &str, include: &str) -> GraphRun {
        GraphRun::start_with(&abot_binary(), config, &["--record", "--record-include", include])
    }

    /// `abot launch CONFIG ARGS` with a given `abot` binary, on a domain of its own.
    pub fn start_with(abot: &std::path::Path, config: &str, args: &[&str]) -> GraphRun {
        let lease = DomainLease::acquire().unwrap();
        let run_dir = std::env::temp_dir().join(format!("abot-graph-{}-{}", std::process::id(), lease.domain));
        // Only an earlier process with our (reused) pid can have left this folder: the domain is
        // ours while the lease lasts. The recorder refuses to write into an existing bag.
        let _ = std::fs::remove_dir_all(&run_dir);
        let mut child = Command::new(abot)
            .args(["launch", config, "--run-dir"])
            .arg(&run_dir)
            .args(args)
            .current_dir(root())
            .env("ROS_DOMAIN_ID", lease.domain.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, lines) = channel();
        let streams: [Box<dyn std::io::Read + Send>; 2] =
            [Box::new(child.stdout.take().unwrap()), Box::new(child.stderr.take().unwrap())];
        for stream in streams {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    let _ = tx.send(line);
                }
            });
        }
        GraphRun { run_dir, child, lines, output: Vec::new(), lease }
    }

    pub fn collect_output(&mut self) {
        while let Ok(line) = self.lines.try_recv() {
            self.output.push(line);
        }
    }

    /// Waits for an output line containing `text` and returns it.
    pub fn wait_for(&mut self, text: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            self.collect_output();
            if let Some(line) = self.output.iter().find(|l| l.contains(text)) {
                return line.clone();
            }
            assert!(Instant::now() < deadline, "no line with {text:?} within {timeout:?}:\n{}", self.output.join("\n"));
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The pid of a node, from the launcher's `started NAME pid=N` line.
    pub fn pid_of(&mut self, node: &str) -> i32 {
        self.wait_for(&format!("started {node} pid="), Duration::from_secs(20));
        // The newest process of the node: the launcher's `restarted NAME pid=N` after a restart.
        let line = self
            .output
            .iter()
            .rev()
            .find(|l| l.contains(&format!("started {node} pid=")) || l.contains(&format!("restarted {node} pid=")))
            .unwrap()
            .clone();
        line.rsplit("pid=").next().unwrap().split_whitespace().next().unwrap().parse().unwrap()
    }

    /// How often the launcher has restarted `node`.
    pub fn restarts_of(&mut self, node: &str) -> usize {
        self.collect_output();
        self.output.iter().filter(|l| l.contains(&format!("restarted {node} pid="))).count()
    }

    /// Sends `signal` to the node's current process.
    pub fn signal_node(&mut self, node: &str, signal: i32) {
        let pid = self.pid_of(node);
        // SAFETY: plain kill(2) to a child of our launcher.
        let sent = unsafe { libc::kill(pid, signal) } == 0;
        assert!(sent, "signal {signal} to {node} (pid {pid}): {}", std::io::Error::last_os_error());
    }

    /// Waits for the launcher to exit by itself.
    pub fn wait_exit(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                std::thread::sleep(Duration::from_millis(100));
                self.collect_output();
                return status;
            }
            assert!(Instant::now() < deadline, "launcher still running after {timeout:?}:\n{}", self.dump());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Sends SIGINT to the launcher, as a terminal's Ctrl-C would.
    pub fn interrupt(&self) {
        // SAFETY: SIGINT to the launcher we started.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGINT) };
    }

    pub fn kill_node(&mut self, node: &str) {
        // As a crash would end it.
        self.signal_node(node, libc::SIGKILL);
    }

    /// Stops the graph; returns whether it exited cleanly.
    pub fn stop(&mut self) -> bool {
        self.interrupt();
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                self.collect_output();
                return status.success();
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn dump(&mut self) -> String {
        self.collect_output();
        self.output.join("\n")
    }
}

impl Drop for GraphRun {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            self.stop();
        }
    }
}

/// Base pose from the sim's ground truth (evaluation only): the grading's own sample type.
pub use abot_metrics::GroundTruth as Truth;

/// A test-side node: records what the graph says, sends what a user would.
pub struct Observer {
    _context: ros2_client::Context,
    _node: ros2_client::Node,
    truth_sub: Subscription<Odometry>,
    lowcmd_sub: Subscription<LowCmd>,
    lowstate_sub: Subscription<LowState>,
    state_sub: Subscription<BehaviorState>,
    status_sub: Subscription<BridgeStatus>,
    arbiter_sub: Subscription<JointTargets>,
    locomotion_sub: Subscription<LocomotionStatus>,
    odom_sub: Subscription<Odometry>,
    tracking_sub: Subscription<TrackingStatus>,
    ik_sub: Subscription<IkStatus>,
    command_pub: Publisher<BehaviorCommand>,
    cmd_vel_pub: Publisher<Twist>,
    goal_pub: Publisher<PoseStamped>,
    estop_pub: Publisher<Bool>,
    pub truth: Vec<Truth>,
    pub lowcmds: Vec<LowCmd>,
    pub lowstates: Vec<LowState>,
    pub states: Vec<BehaviorState>,
    pub status: Option<BridgeStatus>,
    pub arbiter_commands: Vec<JointTargets>,
    pub locomotion: Option<LocomotionStatus>,
    pub odometry: Vec<Odometry>,
    pub tracking: Vec<TrackingStatus>,
    pub ik: Option<IkStatus>,
}

impl Observer {
    pub fn new(domain: u16) -> Observer {
        Observer::new_with_lowcmd_topic(domain, topics::TUTU_LOWCMD.name)
    }

    /// An observer that records the motor commands from `lowcmd_topic` (a replay's remapped name).
    pub fn new_with_lowcmd_topic(domain: u16, lowcmd_topic: &str) -> Observer {
        Observer::on(loopback_context(domain), lowcmd_topic)
    }

    /// An observer of a secured graph, authenticated as `enclave` of `keystore`.
    pub fn secure(domain: u16, keystore: &std::path::Path, enclave: &str) -> Observer {
        Observer::on(crate::secure_context(domain, keystore, enclave), topics::TUTU_LOWCMD.name)
    }

    fn on(context: ros2_client::Context, lowcmd_topic: &str) -> Observer {
        let mut node = create_node(&context, "/", "test_observer").unwrap();
        let record = qos::ros_default().history(History::KeepLast { depth: 5000 });
        Observer {
            truth_sub: Subscription::new(&mut node, topics::GROUND_TRUTH.name, qos::sensor()).unwrap(),
            lowcmd_sub: Subscription::new(&mut node, lowcmd_topic, record.clone()).unwrap(),
            lowstate_sub: Subscription::new(&mut node, topics::LOWSTATE.name, record.clone()).unwrap(),
            state_sub: Subscription::new(&mut node, topics::BEHAVIOR_STATE.name, qos::latched()).unwrap(),
            status_sub: Subscription::new(&mut node, topics::BRIDGE_STATUS.name, qos::ros_default()).unwrap(),
            arbiter_sub: Subscription::new(&mut node, topics::ARBITER_COMMAND.name, record).unwrap(),
            locomotion_sub: Subscription::new(&mut node, topics::LOCOMOTION_STATUS.name, qos::ros_default()).unwrap(),
            odom_sub: Subscription::new(&mut node, topics::ODOM.name, qos::ros_default()).unwrap(),
            tracking_sub: Subscription::new(
                &mut node,
                topics::TRACKING_STATUS.name,
                qos::ros_default().history(History::KeepLast { depth: 1000 }),
            )
            .unwrap(),
            ik_sub: Subscription::new(&mut node, topics::IK_STATUS.name, qos::ros_default()).unwrap(),
            command_pub: Publisher::new(&mut node, topics::BEHAVIOR_COMMAND.name, qos::ros_default()).unwrap(),
            cmd_vel_pub: Publisher::new(&mut node, topics::CMD_VEL.name, qos::ros_default()).unwrap(),
            goal_pub: Publisher::new(&mut node, topics::GOAL_POSE.name, qos::ros_default()).unwrap(),
            estop_pub: Publisher::new(&mut node, topics::ESTOP.name, qos::latched()).unwrap(),
            _context: context,
            _node: node,
            truth: Vec::new(),
            lowcmds: Vec::new(),
            lowstates: Vec::new(),
            states: Vec::new(),
            status: None,
            arbiter_commands: Vec::new(),
            locomotion: None,
            odometry: Vec::new(),
            tracking: Vec::new(),
            ik: None,
        }
    }

    /// Takes everything that has arrived.
    pub fn poll(&mut self) {
        self.truth.extend(self.truth_sub.drain().iter().map(Truth::from_odometry));
        self.lowcmds.extend(self.lowcmd_sub.drain());
        self.lowstates.extend(self.lowstate_sub.drain());
        self.states.extend(self.state_sub.drain());
        self.arbiter_commands.extend(self.arbiter_sub.drain());
        if let Some(s) = self.status_sub.take_latest() {
            self.status = Some(s);
        }
        if let Some(s) = self.locomotion_sub.take_latest() {
            self.locomotion = Some(s);
        }
        self.odometry.extend(self.odom_sub.drain());
        self.tracking.extend(self.tracking_sub.drain());
        if let Some(s) = self.ik_sub.take_latest() {
            self.ik = Some(s);
        }
    }

    /// A publisher of this observer's participant on `topic` (a second writer beside the graph's).
    pub fn publisher<M: abot_msgs::RosMessage>(&mut self, topic: abot_msgs::topic::Topic<M>) -> Publisher<M> {
        Publisher::on(&mut self._node, topic).unwrap()
    }

    /// A subscription of this observer's participant on `topic`, with the declared QoS but keeping
    /// `depth` samples between polls.
    pub fn subscription_keeping<M: abot_msgs::RosMessage>(
        &mut self,
        topic: abot_msgs::topic::Topic<M>,
        depth: usize,
    ) -> Subscription<M> {
        let qos = qos::preset(topic.qos).history(History::KeepLast { depth });
        Subscription::new(&mut self._node, topic.name, qos).unwrap()
    }

    /// A subscription of this observer's participant on `topic`, with the declared QoS.
    pub fn subscription<M: abot_msgs::RosMessage>(&mut self, topic: abot_msgs::topic::Topic<M>) -> Subscription<M> {
        Subscription::new(&mut self._node, topic.name, qos::preset(topic.qos)).unwrap()
    }

    /// Sim time of the newest ground truth.
    pub fn sim_time(&self) -> Nanos {
        self.truth.last().map_or(0, |t| t.time)
    }

    /// Polls until `done` holds or `timeout` of wall time passes; returns whether it held.
    pub fn wait_until(&mut self, timeout: Duration, mut done: impl FnMut(&Observer) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            self.poll();
            if done(self) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        false
    }

    /// Waits until the sim has run to `time`.
    pub fn wait_sim_time(&mut self, time: Nanos, timeout: Duration) {
        assert!(self.wait_until(timeout, |o| o.sim_time() >= time), "sim stuck at {} s", self.sim_time() as f64 / 1e9);
    }

    /// Sends a skill, applied by the arbiter at sim time `at` (0: at once).
    pub fn command(&mut self, skill: &str, at: Nanos) {
        let mut command = BehaviorCommand { skill: skill.into(), ..Default::default() };
        command.header.stamp = to_ros_time(at);
        self.command_pub.publish(command);
    }

    /// Publishes one `/cmd_vel` (v_x, v_y, yaw rate), as a navigation stack would.
    pub fn cmd_vel(&mut self, vx: f64, vy: f64, yaw_rate: f64) {
        let mut t = Twist::default();
        (t.linear.x, t.linear.y, t.angular.z) = (vx, vy, yaw_rate);
        self.cmd_vel_pub.publish(t);
    }

    /// Publishes a `/goal_pose` at (x, y) in `frame`.
    pub fn goal(&mut self, frame: &str, x: f64, y: f64) {
        let mut g = PoseStamped::default();
        g.header.frame_id = frame.into();
        (g.pose.position.x, g.pose.position.y) = (x, y);
        g.pose.orientation.w = 1.0;
        self.goal_pub.publish(g);
    }

    /// Publishes `/cmd_vel` at 20 Hz of sim time (as nav does) from now until sim time `until`,
    /// recording along.
    pub fn drive(&mut self, vx: f64, vy: f64, yaw_rate: f64, until: Nanos, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        let mut next = self.sim_time();
        while self.sim_time() < until {
            assert!(Instant::now() < deadline, "sim stuck at {} s while driving", self.sim_time() as f64 / 1e9);
            self.poll();
            if self.sim_time() >= next {
                self.cmd_vel(vx, vy, yaw_rate);
                next = self.sim_time() + 50_000_000;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Sends a skill with a motion clip (`play`), applied at once.
    pub fn play(&mut self, motion: &str) {
        let command = BehaviorCommand { skill: "play".into(), motion: motion.into(), ..Default::default() };
        self.command_pub.publish(command);
    }

    pub fn estop(&mut self) {
        self.estop_pub.publish(Bool { data: true });
    }

    /// The newest behavior state answering `skill`.
    /// The first `/behavior/state` in `state` stamped at or after `t`.
    /// The arbiter's newest reported state (empty before its first report).
    pub fn state(&self) -> &str {
        self.states.last().map_or("", |s| s.state.as_str())
    }

    pub fn state_since(&self, t: Nanos, state: &str) -> Option<&BehaviorState> {
        self.states.iter().find(|s| abot_runtime::time::from_ros_time(&s.header.stamp) >= t && s.state == state)
    }

    pub fn answer_to(&self, skill: &str) -> Option<&BehaviorState> {
        self.states.iter().rev().find(|s| s.last_command == skill)
    }
}

/// Starts `config`, waits for the arbiter, schedules `stand` 0.1 s of sim time ahead and returns
/// once the robot has had 3 s to stand up.
pub fn start_standing(config: &str) -> (GraphRun, Observer) {
    let graph = GraphRun::start(config);
    let obs = Observer::new(graph.lease.domain);
    stand_up(graph, obs)
}

/// [`start_standing`] for a graph already started, observed by `obs`.
pub fn stand_up(mut graph: GraphRun, mut obs: Observer) -> (GraphRun, Observer) {
    assert!(obs.wait_until(Duration::from_secs(60), |o| !o.states.is_empty() && o.sim_time() > 0), "{}", graph.dump());
    // The arbiter's reader needs a moment to discover our writer (the command topic is volatile).
    std::thread::sleep(Duration::from_millis(300));
    obs.poll();
    let at = obs.sim_time() + 100_000_000;
    obs.command("stand", at);
    obs.wait_sim_time(at + 3_000_000_000, Duration::from_secs(180));
    (graph, obs)
}

/// [`start_standing`], then `walk`: returns once the arbiter forwards the locomotion runner.
pub fn start_walking(config: &str) -> (GraphRun, Observer) {
    let (graph, obs) = start_standing(config);
    walk_on(graph, obs)
}

/// `walk` from standing: returns once the arbiter forwards the locomotion runner.
pub fn walk_on(mut graph: GraphRun, mut obs: Observer) -> (GraphRun, Observer) {
    obs.command("walk", 0);
    assert!(
        obs.wait_until(Duration::from_secs(20), |o| o.states.last().is_some_and(|s| s.state == "locomotion")),
        "not walking: {:?}\n{}",
        obs.states.last(),
        graph.dump()
    );
    (graph, obs)
}

/// Back to a settled `stand` from wherever a fault left the graph (`passive` after a recovery, or
/// still walking): `stand` is sent again until the arbiter is there, then the blend settles. Fails
/// unless the robot then stands upright (tilt under 10°, base above 0.25 m).
pub fn stand_again(graph: &mut GraphRun, obs: &mut Observer, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    while obs.state() != "stand" {
        assert!(Instant::now() < deadline, "never back to `stand` ({})\n{}", obs.state(), graph.dump());
        if ["passive", "locomotion"].contains(&obs.state()) {
            let at = obs.sim_time() + 100_000_000;
            obs.command("stand", at);
            obs.wait_sim_time(at + 2_500_000_000, timeout);
        } else {
            obs.wait_sim_time(obs.sim_time() + 500_000_000, timeout);
        }
    }
    // Settled: the stand blend is over.
    obs.wait_sim_time(obs.sim_time() + 1_000_000_000, timeout);
    let last = *obs.truth.last().unwrap();
    assert!(last.tilt_deg < 10.0 && last.position.z > 0.25, "not standing after recovery: {last:?}\n{}", graph.dump());
}

/// Sim time of one 5 ms motor tick, ns.
pub const TICK: Nanos = 5_000_000;

/// The lockstep stand scenario (launch_configs/sim_stand.yaml): `stand` scheduled at 1.5 s of sim
/// time, the `LowCmd` stream recorded by seq over `window`. With `record` the graph also runs its
/// recorder. Returns the commands sorted by seq, and the run folder.
pub fn stand_scenario_lowcmds(
    window: std::ops::RangeInclusive<Nanos>,
    record: bool,
) -> (Vec<LowCmd>, std::path::PathBuf) {
    let config = "launch_configs/sim_stand.yaml";
    let mut graph = if record { GraphRun::start_recorded(config) } else { GraphRun::start(config) };
    let mut obs = Observer::new(graph.lease.domain);
    // Once the arbiter is up (its latched state arrives), schedule `stand` by stamp: it takes
    // effect at the same sim instant in every run, however long delivery takes.
    assert!(obs.wait_until(Duration::from_secs(30), |o| !o.states.is_empty()), "{}", graph.dump());
    assert!(obs.sim_time() < 1_000_000_000, "the sim ran ahead before the command could be scheduled");
    obs.command("stand", 1_500_000_000);
    let end = *window.end();
    obs.wait_until(Duration::from_secs(120), |o| o.lowcmds.last().is_some_and(|c| c.seq as Nanos * TICK >= end));
    assert!(graph.stop(), "{}", graph.dump());
    let mut cmds: Vec<LowCmd> = obs.lowcmds.into_iter().filter(|c| window.contains(&(c.seq as Nanos * TICK))).collect();
    cmds.sort_by_key(|c| c.seq);
    (cmds, graph.run_dir.clone())
}

/// FNV-1a over the CDR bytes of a command stream.
pub fn stream_hash(cmds: &[LowCmd]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for c in cmds {
        for b in abot_msgs::encode(c).unwrap() {
            h = (h ^ b as u64).wrapping_mul(0x100000001b3);
        }
    }
    h
}
