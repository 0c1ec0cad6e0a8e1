//! `abot soak --minutes N`: random but valid operator and navigation traffic against the realtime
//! demo graph for N minutes: skills, `/cmd_vel` bursts as a planner sends them, goals, clips,
//! e-stop and reset, and kills and stops of the nodes the launcher restarts. It watches what a
//! field test would: falls (the sim's ground truth, grading only), joint limits as the bridge saw
//! them (`/motor_bridge/lowstate`), the bridge's 200 Hz deadlines, message loss, and every node's RSS and CPU
//! over time (a CSV and a plot). It fails on a fall outside recovery, on any limit violation (those
//! while the robot lies damped after a fall are the fall's, counted apart), on a node whose RSS
//! grows beyond a bound, and on a graph that does not come back from a fault.
//!
//! What the operator does next is a pure function of the arbiter's state and a seeded generator
//! ([`next_action`]); the rest is the shell that carries it out and measures.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitCode};
use std::time::{Duration, Instant};

use abot_msgs::abot_msgs::msg::{BehaviorCommand, BehaviorState, BridgeStatus, LowState};
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::std_msgs::msg::Bool;
use abot_msgs::topics;
use abot_robot::profile::{CommandEnvelope, RobotProfile};
use abot_robot::RobotModel;
use abot_runtime::dds::DomainLease;
use abot_runtime::{NodeFile, NodeSetup, Publisher, Shell, Subscription};
use anyhow::{bail, Context, Result};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use abot_metrics::POSITION_SLACK_RAD;

use crate::bench::{cpu_seconds, graph_processes, launch_quietly};
use crate::eval::repo_root;

/// The nodes the demo graph restarts on failure: the soak kills and stops only these (the sim is
/// the robot, and the bridge never restarts by design).
pub const FAULTABLE: [&str; 3] = ["behavior_arbiter", "perceptive_locomotion", "motion_tracker"];
const ARBITER: &str = "behavior_arbiter";

/// Arbiter states in which the robot must be up on its feet (once settled).
const UPRIGHT: [&str; 4] = ["stand", "locomotion", "brake", "tracking"];
/// How long a state (and the bridge's OK) must have lasted before the robot must be upright.
const SETTLED: Duration = Duration::from_millis(1500);
/// The arbiter publishes its state at 10 Hz: silent this long, it is not there.
const ARBITER_SILENT: Duration = Duration::from_secs(1);
/// Longest a fault may keep the graph from a settled state before the soak fails.
const RECOVERY_TIMEOUT: Duration = Duration::from_secs(45);
/// Tipped over this long, the robot is taken as stranded (stand-up refuses beyond 45 deg): the soak
/// rights it through the sim (`/sim/right`), as a person rights a real robot, and goes on.
const STRANDED: Duration = Duration::from_secs(10);
/// Tipped beyond this, the robot counts as tipped over for [`STRANDED`]: one lying on its side at
/// 40–45 deg tips past the stand-up's 45 deg guard when it tries, and drops back below it
/// (`abot soak --seed 2` tried 40 times).
const STRANDED_TILT_DEG: f64 = 35.0;
/// Or this many `stand`s in a row that did not stand the robot up (one lying at ~30 deg rolled
/// past the stand-up's guard on each try and dropped back below 35 deg: `abot soak --seed 2`).
const STRANDED_STANDS: u32 = 3;

/// What the operator (or the navigation stack) does next.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    Stand,
    /// `walk`, then `/cmd_vel` at 20 Hz: each (command, seconds); `None` is a silent planner.
    Walk(Vec<(Option<Vector3<f64>>, f64)>),
    /// `/cmd_vel` from `stand` with no skill (the graph's `cmd_vel_skill` starts the walk).
    Nav(Vec<(Option<Vector3<f64>>, f64)>),
    /// A `/goal_pose` (x, y) in `base` or `odom` (relative to where the robot is).
    Goal {
        frame: &'static str,
        x: f64,
        y: f64,
    },
    Play(String),
    LieDown,
    Damp,
    /// Latch the e-stop for this long, then `estop_reset`.
    Estop(f64),
    /// Kill (SIGKILL) or stop (SIGSTOP for `stop_s`, then SIGCONT) a node, `after_s` into a walk,
    /// a clip or standing.
    Fault {
        node: &'static str,
        stop_s: Option<f64>,
        during: During,
        after_s: f64,
    },
    /// Leave the graph alone this long.
    Idle(f64),
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum During {
    Stand,
    Walk,
    /// While playing this clip.
    Clip(String),
}

impl Action {
    /// What exactly was asked (the commands of a walk, the goal, the clip), for the action log.
    pub fn detail(&self) -> String {
        let list = |l: &[(Option<Vector3<f64>>, f64)]| {
            l.iter()
                .map(|(c, s)| match c {
                    Some(c) => format!("({:.2} {:.2} {:.2}) {s:.1}s", c.x, c.y, c.z),
                    None => format!("silent {s:.1}s"),
                })
                .collect::<Vec<_>>()
                .join("; ")
        };
        match self {
            Action::Walk(l) | Action::Nav(l) => list(l),
            Action::Goal { frame, x, y } => format!("({x:.2} {y:.2}) in {frame}"),
            Action::Play(clip) => clip.clone(),
            Action::Estop(s) | Action::Idle(s) => format!("{s:.1}s"),
            Action::Fault { stop_s, during, after_s, .. } => format!(
                "{} {after_s:.1}s into {during:?}",
                stop_s.map_or("kill".to_string(), |s| format!("stop {s:.1}s"))
            ),
            Action::Stand | Action::LieDown | Action::Damp => String::new(),
        }
    }

    pub fn label(&self) -> String {
        match self {
            Action::Stand => "stand".into(),
            Action::Walk(_) => "walk".into(),
            Action::Nav(_) => "nav".into(),
            Action::Goal { frame, .. } => format!("goal_{frame}"),
            Action::Play(_) => "play".into(),
            Action::LieDown => "lie_down".into(),
            Action::Damp => "damp".into(),
            Action::Estop(_) => "estop".into(),
            Action::Fault { node, stop_s, .. } => {
                format!("{}_{node}", if stop_s.is_some() { "stop" } else { "kill" })
            }
            Action::Idle(_) => "idle".into(),
        }
    }
}

/// A planner's commands: uniform inside the envelope (a quarter of them zero or silent), 1–4 s each.
fn commands(rng: &mut StdRng, envelope: &CommandEnvelope, count: usize) -> Vec<(Option<Vector3<f64>>, f64)> {
    (0..count)
        .map(|_| {
            let roll: f64 = rng.random();
            let command = if roll < 0.1 {
                None
            } else if roll < 0.25 {
                Some(Vector3::zeros())
            } else {
                Some(crate::eval_envelope::uniform_in(envelope, rng))
            };
            (command, rng.random_range(1.0..4.0))
        })
        .collect()
}

/// The next action for the arbiter's current state (`None`: the arbiter is not there). Every
/// action is one the state graph allows from that state; `faults` weighs node kills and stops.
pub fn next_action(
    rng: &mut StdRng,
    state: Option<&str>,
    clips: &[String],
    envelope: &CommandEnvelope,
    faults: bool,
) -> Action {
    let fault_weight = if faults { 0.1 } else { 0.0 };
    let pick = |rng: &mut StdRng, weights: &[f64]| {
        let total: f64 = weights.iter().sum();
        let mut roll = rng.random_range(0.0..total);
        for (k, w) in weights.iter().enumerate() {
            if roll < *w {
                return k;
            }
            roll -= w;
        }
        weights.len() - 1
    };
    let fault = |rng: &mut StdRng, during: During| {
        let nodes: &[&'static str] = match during {
            During::Clip(_) => &[ARBITER, "motion_tracker"],
            During::Walk => &[ARBITER, "perceptive_locomotion"],
            During::Stand => &FAULTABLE,
        };
        let node = nodes[rng.random_range(0..nodes.len())];
        let stop_s = rng.random::<bool>().then(|| rng.random_range(0.3..1.5));
        Action::Fault { node, stop_s, during, after_s: rng.random_range(0.5..3.0) }
    };
    match state {
        Some("passive" | "damp" | "recovery_fold") => match pick(rng, &[0.85, 0.05, 0.1]) {
            0 => Action::Stand,
            1 => Action::Estop(rng.random_range(0.5..2.0)),
            _ => Action::Idle(rng.random_range(0.5..3.0)),
        },
        Some("stand") => {
            let count = rng.random_range(2..5);
            match pick(rng, &[0.22, 0.14, 0.12, 0.16, 0.05, 0.03, 0.04, 0.08, fault_weight]) {
                0 => Action::Walk(commands(rng, envelope, count)),
                1 => {
                    // A planner's first command moves (a zero or silence would not start the walk).
                    let mut list = commands(rng, envelope, count);
                    list.insert(0, (Some(Vector3::new(0.3, 0.0, 0.0)), 1.0));
                    Action::Nav(list)
                }
                2 => goal(rng),
                3 => Action::Play(clips[rng.random_range(0..clips.len())].clone()),
                4 => Action::LieDown,
                5 => Action::Damp,
                6 => Action::Estop(rng.random_range(0.5..2.0)),
                7 => Action::Idle(rng.random_range(1.0..4.0)),
                _ => {
                    let during = match rng.random_range(0..3) {
                        0 => During::Stand,
                        1 => During::Walk,
                        _ => During::Clip(clips[rng.random_range(0..clips.len())].clone()),
                    };
                    fault(rng, during)
                }
            }
        }
        Some("locomotion") => {
            let count = rng.random_range(1..4);
            match pick(rng, &[0.35, 0.15, 0.3, 0.05, 0.03, fault_weight]) {
                0 => Action::Walk(commands(rng, envelope, count)),
                1 => goal(rng),
                2 => Action::Stand,
                3 => Action::LieDown,
                4 => Action::Estop(rng.random_range(0.5..2.0)),
                _ => fault(rng, During::Walk),
            }
        }
        _ => Action::Idle(0.5),
    }
}

fn goal(rng: &mut StdRng) -> Action {
    let frame = if rng.random::<bool>() { "base" } else { "odom" };
    Action::Goal { frame, x: rng.random_range(-1.0..2.0), y: rng.random_range(-1.0..1.0) }
}

/// Joint-limit violations seen in one robot state (URDF joint order, as `/motor_bridge/lowstate` carries it).
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct LimitWorst {
    /// Beyond the position range, rad (worst).
    pub position_excess: f64,
    /// |dq| / velocity limit (worst).
    pub velocity_ratio: f64,
    /// |tau| / effort limit (worst).
    pub torque_ratio: f64,
    /// A NaN or infinite position, velocity or torque (a state the bridge passed on unchecked).
    pub non_finite: bool,
}

impl LimitWorst {
    pub fn of(model: &RobotModel, state: &LowState) -> LimitWorst {
        let mut worst = LimitWorst::default();
        for (j, m) in state.motor_state.iter().enumerate().take(model.num_joints()) {
            let l = model.limits(j);
            worst.position_excess = worst.position_excess.max(l.position_excess(m.q));
            worst.velocity_ratio = worst.velocity_ratio.max(m.dq.abs() / l.velocity);
            worst.torque_ratio = worst.torque_ratio.max(m.tau_est.abs() / l.effort);
            worst.non_finite |= !(m.q.is_finite() && m.dq.is_finite() && m.tau_est.is_finite());
        }
        worst
    }

    pub fn max(self, other: LimitWorst) -> LimitWorst {
        LimitWorst {
            position_excess: self.position_excess.max(other.position_excess),
            velocity_ratio: self.velocity_ratio.max(other.velocity_ratio),
            torque_ratio: self.torque_ratio.max(other.torque_ratio),
            non_finite: self.non_finite || other.non_finite,
        }
    }

    /// Which limits this state violates.
    pub fn violations(&self) -> Vec<&'static str> {
        let mut out = Vec::new();
        if self.position_excess > POSITION_SLACK_RAD {
            out.push("position");
        }
        if self.velocity_ratio > 1.0 {
            out.push("velocity");
        }
        if self.torque_ratio > 1.0 {
            out.push("torque");
        }
        if self.non_finite {
            out.push("non-finite");
        }
        out
    }
}

/// Joints pressed past their range (beyond [`POSITION_SLACK_RAD`]) while the motors were limp after
/// a fall or a fault, until each is back inside: the behaviour that takes such a leg over (the
/// recovery's fold, a stand-up) starts from where the floor left it, and the first samples of its
/// bringing the joint back are the limp phase's overtravel, not its own. Once a joint is back
/// within the slack, anything past it again counts as any violation.
#[derive(Debug, Default, Clone)]
pub struct PressedWhileLimp(Vec<bool>);

impl PressedWhileLimp {
    /// Takes one robot state (URDF joint order); returns whether its position violation, if any,
    /// is carried over from the limp phase (every joint beyond the slack was pressed there while
    /// limp and has not been back inside since).
    pub fn carried_over(&mut self, model: &RobotModel, state: &LowState, limp: bool) -> bool {
        let n = model.num_joints();
        self.0.resize(n, false);
        let mut carried = true;
        for (j, m) in state.motor_state.iter().enumerate().take(n) {
            let beyond = model.limits(j).position_excess(m.q) > POSITION_SLACK_RAD;
            self.0[j] = beyond && (limp || self.0[j]);
            carried &= !beyond || self.0[j];
        }
        carried
    }
}

/// One resource sample of one process.
#[derive(Debug, Clone)]
pub struct Usage {
    pub t_s: f64,
    pub node: String,
    pub pid: u32,
    pub rss_mb: f64,
    pub cpu_pct: f64,
}

/// Per node, the largest RSS growth of any one process lifetime from its first sample after
/// `warmup_s` of life to its last, MB (a restarted node starts a new lifetime).
pub fn rss_growth(samples: &[Usage], warmup_s: f64) -> BTreeMap<String, f64> {
    let mut lives: BTreeMap<(String, u32), Vec<&Usage>> = BTreeMap::new();
    for s in samples {
        lives.entry((s.node.clone(), s.pid)).or_default().push(s);
    }
    let mut out: BTreeMap<String, f64> = BTreeMap::new();
    for ((node, _), life) in lives {
        let start = life[0].t_s;
        let Some(first) = life.iter().find(|s| s.t_s - start >= warmup_s) else { continue };
        let growth = life.last().map_or(0.0, |l| l.rss_mb - first.rss_mb);
        let entry = out.entry(node).or_insert(f64::NEG_INFINITY);
        *entry = entry.max(growth);
    }
    out
}

fn rss_mb(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

pub struct SoakOptions {
    pub minutes: f64,
    pub seed: u64,
    pub config: PathBuf,
    pub out: Option<PathBuf>,
    pub rss_growth_mb: f64,
    pub faults: bool,
    pub sample_s: f64,
}

/// A fall, or the robot down where it should stand.
#[derive(Debug, Clone)]
struct FallEvent {
    t_s: f64,
    outside_recovery: bool,
    state: String,
    watchdog: u8,
    tilt_deg: f64,
    height_m: f64,
}

/// The running soak: the graph, the operator's endpoints, and everything measured so far.
struct Soak {
    start: Instant,
    /// Set by SIGINT or SIGTERM (Ctrl-C): the soak ends, stops the graph and reports.
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    graph: Child,
    run_dir: PathBuf,
    model: RobotModel,
    truth: Subscription<Odometry>,
    states: Subscription<BehaviorState>,
    bridge: Subscription<BridgeStatus>,
    relayed: Subscription<LowState>,
    robot: Subscription<LowState>,
    odom: Subscription<Odometry>,
    skills: Publisher<BehaviorCommand>,
    cmd_vel: Publisher<Twist>,
    goals: Publisher<PoseStamped>,
    estop: Publisher<Bool>,
    /// The sim's helping hand (`/sim/right`).
    right: Publisher<abot_msgs::std_msgs::msg::String>,
    /// When and why the robot was righted by hand.
    righted: Vec<(f64, String)>,
    state: Option<BehaviorState>,
    state_at: Instant,
    state_since: Instant,
    watchdog: u8,
    watchdog_since: Instant,
    first_bridge: Option<BridgeStatus>,
    last_bridge: Option<BridgeStatus>,
    worst_jitter_p99_us: f64,
    worst_jitter_max_us: f64,
    odom_pose: Option<(f64, f64, f64)>,
    /// A fall is being recorded: until the robot stands again, no second one.
    in_fall: bool,
    falls: Vec<FallEvent>,
    /// The soak itself put the robot down (e-stop, damp, lie_down, the arbiter faulted): a fall
    /// while this holds is the fault response's, not the robot's. Cleared once it stands again.
    deliberate: Option<Instant>,
    /// The newest ground-truth sample (grading only).
    last_truth: Option<abot_metrics::GroundTruth>,
    /// Since when the robot has lain tipped over (beyond the fall tilt), wall time.
    tipped_since: Option<Instant>,
    /// The robot lies tipped over and cannot right itself: why (cleared once righted).
    stranded: Option<String>,
    /// `stand`s in a row that did not stand the robot up.
    failed_stands: u32,
    worst_tilt_deg: f64,
    limits: LimitWorst,
    violations: BTreeMap<&'static str, u64>,
    /// Violations while the motors were limp (damped or passive) after a fall or a fault the soak
    /// caused (e-stop, damp, lie_down, the arbiter killed or stopped): the floor pushing a leg
    /// past its limit with no stiffness to hold it. The fall, or the fault's response, is what is
    /// graded; they are counted apart, not failed on. Those of a fall response, a fold or a
    /// stand-up count as any other, except a joint's position still past its range from the limp
    /// phase until it is back inside ([`PressedWhileLimp`]).
    violations_down: BTreeMap<&'static str, u64>,
    pressed_while_limp: PressedWhileLimp,
    /// The first violations, each with whether it was counted apart (above), as a CSV line:
    /// (t, what, joint, value, limit, arbiter state, bridge watchdog, action, limp after a fall or
    /// the soak's fault).
    violation_log: Vec<(bool, String)>,
    states_checked: u64,
    /// The action being carried out, for the logs.
    action: String,
    relayed_seq: Option<u32>,
    relayed_gaps: u64,
    relayed_count: u64,
    robot_seq: Option<u32>,
    robot_gaps: u64,
    robot_count: u64,
    recoveries: BTreeMap<String, u64>,
    usage: Vec<Usage>,
    cpu_prev: BTreeMap<u32, (f64, f64)>,
    next_sample: f64,
    sample_s: f64,
}

impl Soak {
    fn t(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn arbiter_state(&self) -> Option<&str> {
        (self.state_at.elapsed() < ARBITER_SILENT).then(|| self.state.as_ref().map(|s| s.state.as_str())).flatten()
    }

    /// Whether the robot must be on its feet now: the arbiter (alive) has held an upright state,
    /// and the bridge its OK, for a while. Clips may bring the base low, so only tilt counts there.
    fn must_stand(&self) -> bool {
        self.arbiter_state().is_some_and(|s| UPRIGHT.contains(&s) && s != "tracking")
            && self.state_since.elapsed() >= SETTLED
            && self.watchdog == BridgeStatus::WATCHDOG_OK
            && self.watchdog_since.elapsed() >= SETTLED
    }

    fn interrupted(&self) -> bool {
        self.stop.load(std::sync::atomic::Ordering::Relaxed)
    }

    fn poll(&mut self) -> Result<()> {
        if self.interrupted() {
            bail!("interrupted");
        }
        if let Some(status) = self.graph.try_wait()? {
            bail!(
                "the graph exited ({status}) at {:.1} s; see {}",
                self.t(),
                self.run_dir.join("launch.log").display()
            );
        }
        let mut tilt_fault = None;
        for s in self.states.drain() {
            let changed = self.state.as_ref().is_none_or(|old| old.state != s.state);
            if changed {
                self.state_since = Instant::now();
                if s.state.starts_with("recovery") || s.state == "fall" {
                    *self.recoveries.entry(format!("{} ({})", s.state, s.reason)).or_default() += 1;
                }
                // The tilt guard tripped on its feet: a fall, even if the robot lands on its belly.
                if UPRIGHT.contains(&s.previous_state.as_str()) && s.reason.contains("tilt") {
                    tilt_fault = Some(s.state.clone());
                }
            }
            self.state = Some(s);
            self.state_at = Instant::now();
        }
        for b in self.bridge.drain() {
            if b.watchdog != self.watchdog {
                self.watchdog = b.watchdog;
                self.watchdog_since = Instant::now();
            }
            self.worst_jitter_p99_us = self.worst_jitter_p99_us.max(b.jitter_p99_us);
            self.worst_jitter_max_us = self.worst_jitter_max_us.max(b.jitter_max_us);
            if self.first_bridge.is_none() {
                self.first_bridge = Some(b.clone());
            }
            self.last_bridge = Some(b);
        }
        for o in self.odom.drain() {
            let q = &o.pose.pose.orientation;
            let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
            self.odom_pose = Some((o.pose.pose.position.x, o.pose.pose.position.y, yaw));
        }
        for s in self.relayed.drain() {
            self.relayed_count += 1;
            if let Some(prev) = self.relayed_seq {
                self.relayed_gaps += u64::from(s.seq.wrapping_sub(prev).saturating_sub(1).min(1000));
            }
            self.relayed_seq = Some(s.seq);
            let worst = LimitWorst::of(&self.model, &s);
            let damped = self.watchdog >= BridgeStatus::WATCHDOG_DAMPING
                || self.state.as_ref().is_some_and(|st| matches!(st.state.as_str(), "damp" | "passive"));
            let down = damped && (self.in_fall || self.deliberate.is_some());
            let carried_over = self.pressed_while_limp.carried_over(&self.model, &s, down);
            for v in worst.violations() {
                let down = down || (v == "position" && carried_over);
                let counts = if down { &mut self.violations_down } else { &mut self.violations };
                *counts.entry(v).or_default() += 1;
                if self.violation_log.len() < 200 {
                    let line = self.describe_violation(&s, v, down);
                    self.violation_log.push((down, line));
                }
            }
            self.limits = self.limits.max(worst);
            self.states_checked += 1;
        }
        for s in self.robot.drain() {
            self.robot_count += 1;
            if let Some(prev) = self.robot_seq {
                self.robot_gaps += u64::from(s.seq.wrapping_sub(prev).saturating_sub(1).min(1000));
            }
            self.robot_seq = Some(s.seq);
        }
        let must_stand = self.must_stand();
        // Standing again (in a state entered after whatever put it down, and upright): the
        // episode is over.
        let upright = self.last_truth.is_some_and(|g| g.tilt_deg < 20.0 && g.position.z > 0.2);
        if must_stand && upright {
            if self.deliberate.is_some_and(|at| self.state_since > at) {
                self.deliberate = None;
            }
            self.in_fall = false;
        }
        for odom in self.truth.drain() {
            let g = abot_metrics::GroundTruth::from_odometry(&odom);
            self.worst_tilt_deg = self.worst_tilt_deg.max(g.tilt_deg);
            self.last_truth = Some(g);
            let tipped = g.tilt_deg > abot_metrics::FALL_TILT_DEG;
            let down = must_stand && g.position.z < abot_metrics::FALL_HEIGHT_M;
            if (tipped || down || tilt_fault.is_some()) && !self.in_fall {
                self.in_fall = true;
                let state = self.state.as_ref().map(|s| s.state.clone()).unwrap_or_default();
                self.falls.push(FallEvent {
                    t_s: self.t(),
                    outside_recovery: self.deliberate.is_none(),
                    state: tilt_fault.take().map_or(state, |s| format!("{s} (tilt guard)")),
                    watchdog: self.watchdog,
                    tilt_deg: g.tilt_deg,
                    height_m: g.position.z,
                });
            }
            match (g.tilt_deg > STRANDED_TILT_DEG, self.tipped_since) {
                (false, _) => self.tipped_since = None,
                (true, None) => self.tipped_since = Some(Instant::now()),
                (true, Some(since)) if since.elapsed() > STRANDED && self.stranded.is_none() => {
                    self.stranded = Some(format!(
                        "the robot has lain tipped over ({:.0} deg) for {:.0} s and cannot stand up by itself",
                        g.tilt_deg,
                        since.elapsed().as_secs_f64()
                    ));
                }
                _ => {}
            }
        }
        if self.t() >= self.next_sample {
            self.sample_usage();
            self.next_sample += self.sample_s;
        }
        Ok(())
    }

    /// Which joint broke which limit, by how much, and what the graph was doing.
    fn describe_violation(&self, s: &LowState, what: &str, down: bool) -> String {
        let mut worst = (String::new(), f64::NAN, f64::NAN, f64::NEG_INFINITY);
        for (j, m) in s.motor_state.iter().enumerate().take(self.model.num_joints()) {
            let l = self.model.limits(j);
            let (value, limit, excess) = match what {
                "position" => (m.q, if m.q < l.lower { l.lower } else { l.upper }, l.position_excess(m.q)),
                "velocity" => (m.dq, l.velocity, m.dq.abs() / l.velocity),
                "torque" => (m.tau_est, l.effort, m.tau_est.abs() / l.effort),
                _ => (
                    m.q,
                    f64::NAN,
                    if m.q.is_finite() && m.dq.is_finite() && m.tau_est.is_finite() { 0.0 } else { 1.0 },
                ),
            };
            if excess > worst.3 {
                worst = (self.model.joint_names()[j].clone(), value, limit, excess);
            }
        }
        format!(
            "{:.2},{what},{},{:.4},{:.4},{},{},{},{}",
            self.t(),
            worst.0,
            worst.1,
            worst.2,
            self.state.as_ref().map_or("-", |st| st.state.as_str()),
            self.watchdog,
            self.action,
            down
        )
    }

    fn sample_usage(&mut self) {
        let t_s = self.t();
        let mut processes = graph_processes(&self.run_dir);
        processes.push(("abot_launch".into(), self.graph.id()));
        for (node, pid) in processes {
            let (Some(cpu), Some(rss)) = (cpu_seconds(pid), rss_mb(pid)) else { continue };
            let cpu_pct = match self.cpu_prev.get(&pid) {
                Some((t0, c0)) if t_s > *t0 => (cpu - c0) / (t_s - t0) * 100.0,
                _ => f64::NAN,
            };
            self.cpu_prev.insert(pid, (t_s, cpu));
            self.usage.push(Usage { t_s, node, pid, rss_mb: rss, cpu_pct });
        }
    }

    /// Polls for `seconds`, calling `each` about every 50 ms (e.g. to send `/cmd_vel` at 20 Hz).
    fn pump(&mut self, seconds: f64, mut each: impl FnMut(&mut Soak)) -> Result<()> {
        let until = Instant::now() + Duration::from_secs_f64(seconds.max(0.0));
        let mut next = Instant::now();
        while Instant::now() < until {
            self.poll()?;
            if Instant::now() >= next {
                each(self);
                next += Duration::from_millis(50);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(())
    }

    fn wait_for(&mut self, timeout: f64, done: impl Fn(&Soak) -> bool) -> Result<bool> {
        let until = Instant::now() + Duration::from_secs_f64(timeout);
        while Instant::now() < until {
            self.poll()?;
            if done(self) {
                return Ok(true);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(false)
    }

    /// Sends a skill and waits for the arbiter's answer: accepted, refused (with the reason), or
    /// no answer.
    fn skill(&mut self, skill: &str, motion: &str) -> Result<std::result::Result<(), String>> {
        let before = self.state.as_ref().map(|s| s.commands_received);
        self.skills.publish(BehaviorCommand { skill: skill.into(), motion: motion.into(), ..Default::default() });
        let answered = |s: &Soak| {
            s.state.as_ref().is_some_and(|st| Some(st.commands_received) != before && st.last_command == skill)
        };
        if !self.wait_for(3.0, answered)? {
            return Ok(Err(format!("no answer to `{skill}` within 3 s")));
        }
        let state = self.state.as_ref().expect("answered");
        Ok(if state.last_command_accepted { Ok(()) } else { Err(state.reason.clone()) })
    }

    fn send_cmd_vel(&mut self, command: Vector3<f64>) {
        let mut t = Twist::default();
        (t.linear.x, t.linear.y, t.angular.z) = (command.x, command.y, command.z);
        self.cmd_vel.publish(t);
    }

    fn drive(&mut self, list: &[(Option<Vector3<f64>>, f64)]) -> Result<()> {
        for (command, seconds) in list {
            let command = *command;
            self.pump(*seconds, |s| {
                if let Some(c) = command {
                    s.send_cmd_vel(c);
                }
            })?;
        }
        Ok(())
    }

    fn in_state(&mut self, state: &'static str, timeout: f64) -> Result<bool> {
        self.wait_for(timeout, |s| s.arbiter_state() == Some(state))
    }

    fn pid_of(&self, node: &str) -> Option<u32> {
        graph_processes(&self.run_dir).into_iter().find(|(n, _)| n == node).map(|(_, pid)| pid)
    }

    /// Carries out one action; `Err(..)` of the inner result is a finding (a refusal, a graph
    /// that did not do what the action asks), the outer error a soak that cannot go on.
    fn act(&mut self, action: &Action) -> Result<std::result::Result<(), String>> {
        // A fault of the arbiter is marked when the signal goes out (below), not here: a walk
        // before it would end the episode before it began.
        if matches!(action, Action::Estop(_) | Action::Damp | Action::LieDown) {
            self.deliberate = Some(Instant::now());
        }
        Ok(match action {
            Action::Idle(s) => {
                self.pump(*s, |_| {})?;
                Ok(())
            }
            Action::Stand => {
                let answer = self.skill("stand", "")?;
                if answer.is_ok() && !self.in_state("stand", 6.0)? {
                    self.failed_stands += 1;
                    if self.failed_stands >= STRANDED_STANDS && self.stranded.is_none() {
                        let tilt = self.last_truth.map_or(f64::NAN, |g| g.tilt_deg);
                        self.stranded = Some(format!(
                            "{} `stand`s in a row did not stand the robot up (tilt {tilt:.0} deg)",
                            self.failed_stands
                        ));
                    }
                    Err(format!("not standing 6 s after `stand` ({:?})", self.arbiter_state()))
                } else {
                    self.failed_stands = 0;
                    // An operator waits for the robot to settle (the blend from walking) before the
                    // next skill: `walk` and `play` need the joints near `nominal`.
                    self.pump(1.0, |_| {})?;
                    answer
                }
            }
            Action::Walk(list) => {
                if self.arbiter_state() == Some("stand") {
                    if let Err(e) = self.skill("walk", "")? {
                        return Ok(Err(e));
                    }
                }
                self.drive(list)?;
                Ok(())
            }
            Action::Nav(list) => {
                self.drive(list)?;
                Ok(())
            }
            Action::Goal { frame, x, y } => {
                let mut g = PoseStamped::default();
                g.header.frame_id = (*frame).into();
                let (gx, gy) = match (frame, self.odom_pose) {
                    (&"odom", Some((ox, oy, yaw))) => {
                        (ox + x * yaw.cos() - y * yaw.sin(), oy + x * yaw.sin() + y * yaw.cos())
                    }
                    (&"odom", None) => return Ok(Err("no /odom to place an odom goal".into())),
                    _ => (*x, *y),
                };
                (g.pose.position.x, g.pose.position.y, g.pose.orientation.w) = (gx, gy, 1.0);
                let before = self.state.as_ref().map(|s| s.commands_received);
                self.goals.publish(g);
                let reached = |s: &Soak| {
                    s.state.as_ref().is_some_and(|st| {
                        Some(st.commands_received) != before
                            && st.last_command == "goal_pose"
                            && (!st.last_command_accepted || st.reason == "goal reached")
                    })
                };
                if !self.wait_for(30.0, reached)? {
                    return Ok(Err("goal not reached within 30 s".into()));
                }
                let st = self.state.as_ref().expect("answered");
                if st.last_command_accepted {
                    Ok(())
                } else {
                    Err(st.reason.clone())
                }
            }
            Action::Play(clip) => {
                let answer = self.skill("play", clip)?;
                if answer.is_ok() {
                    // Clips last up to ~10 s; then `next_when_done` blends back to `stand`.
                    self.wait_for(1.0, |s| s.arbiter_state() == Some("tracking"))?;
                    if !self.wait_for(20.0, |s| s.arbiter_state() != Some("tracking"))? {
                        return Ok(Err(format!("clip `{clip}` still playing after 20 s")));
                    }
                }
                answer
            }
            Action::LieDown => {
                let answer = self.skill("lie_down", "")?;
                if answer.is_ok() && !self.in_state("passive", 6.0)? {
                    Err("not passive 6 s after `lie_down`".into())
                } else {
                    answer
                }
            }
            Action::Damp => {
                let answer = self.skill("damp", "")?;
                self.pump(1.5, |_| {})?;
                answer
            }
            Action::Estop(hold) => {
                self.estop.publish(Bool { data: true });
                let latched = |s: &Soak| s.last_bridge.as_ref().is_some_and(|b| b.estop_latched);
                if !self.wait_for(2.0, latched)? {
                    return Ok(Err("the bridge did not latch the e-stop within 2 s".into()));
                }
                self.pump(*hold, |_| {})?;
                // Released on the topic first, so a node that (re)joins later does not latch again.
                self.estop.publish(Bool { data: false });
                let answer = self.skill("estop_reset", "")?;
                let released = |s: &Soak| s.last_bridge.as_ref().is_some_and(|b| !b.estop_latched);
                if answer.is_ok() && !self.wait_for(2.0, released)? {
                    Err("the bridge still latched 2 s after `estop_reset`".into())
                } else {
                    answer
                }
            }
            Action::Fault { node, stop_s, during, after_s } => {
                let list = vec![(Some(Vector3::new(0.4, 0.0, 0.2)), *after_s)];
                match during {
                    During::Walk => {
                        if self.arbiter_state() == Some("stand") {
                            if let Err(e) = self.skill("walk", "")? {
                                return Ok(Err(e));
                            }
                        }
                        self.drive(&list)?;
                    }
                    During::Clip(clip) => {
                        if let Err(e) = self.skill("play", clip)? {
                            return Ok(Err(e));
                        }
                        self.pump(*after_s, |_| {})?;
                    }
                    During::Stand => self.pump(*after_s, |_| {})?,
                }
                let Some(pid) = self.pid_of(node) else { return Ok(Err(format!("{node} is not running"))) };
                let walking = matches!(during, During::Walk);
                let command = Vector3::new(0.4, 0.0, 0.2);
                if *node == ARBITER {
                    // Losing the arbiter damps the robot where it stands or walks (the bridge's
                    // watchdog): on the floor is an accepted outcome from here on.
                    self.deliberate = Some(Instant::now());
                }
                match stop_s {
                    None => {
                        // SAFETY: a signal to a process of the graph we started.
                        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                    }
                    Some(s) => {
                        // SAFETY: as above.
                        unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
                        // Navigation goes on sending while the node is stopped.
                        self.pump(*s, |soak| {
                            if walking {
                                soak.send_cmd_vel(command);
                            }
                        })?;
                        // SAFETY: as above.
                        unsafe { libc::kill(pid as i32, libc::SIGCONT) };
                    }
                }
                self.pump(1.0, |soak| {
                    if walking {
                        soak.send_cmd_vel(command);
                    }
                })?;
                self.recover(node)?
            }
        })
    }

    /// A stranded robot is set back on its belly where it lies (the sim's `/sim/right`; a person
    /// does it for a real robot), then the graph is left to settle. Not a failure by itself: the
    /// fall that stranded it is graded on its own.
    fn right_by_hand(&mut self, why: &str) -> Result<()> {
        eprintln!("\nsoak: righting the robot by hand: {why}");
        self.righted.push((self.t(), why.to_string()));
        self.right.publish(abot_msgs::std_msgs::msg::String { data: why.to_string() });
        let righted = |s: &Soak| s.last_truth.is_some_and(|g| g.tilt_deg < 10.0);
        if !self.wait_for(5.0, righted)? {
            bail!("the sim did not right the robot within 5 s of /sim/right");
        }
        // Left lying folded and damped: the next `stand` gets it up.
        self.pump(1.0, |_| {})?;
        self.stranded = None;
        self.tipped_since = None;
        self.failed_stands = 0;
        Ok(())
    }

    /// After a fault: the graph settles (an arbiter speaking, in a state the operator can go on
    /// from) and the faulted node is running again.
    fn recover(&mut self, node: &str) -> Result<std::result::Result<(), String>> {
        let settled = |s: &Soak| {
            matches!(s.arbiter_state(), Some("stand" | "passive" | "locomotion" | "damp"))
                && s.state_since.elapsed() > Duration::from_millis(500)
        };
        if !self.wait_for(RECOVERY_TIMEOUT.as_secs_f64(), |s| settled(s) || s.stranded.is_some())? {
            bail!(
                "the graph did not settle within {RECOVERY_TIMEOUT:?} after a fault of {node} ({:?})",
                self.arbiter_state()
            );
        }
        if self.stranded.is_none()
            && self.pid_of(node).is_none()
            && !self.wait_for(15.0, |s| s.pid_of(node).is_some())?
        {
            bail!("{node} was not restarted within 15 s");
        }
        Ok(Ok(()))
    }
}

/// `abot soak`.
pub fn soak(options: SoakOptions) -> Result<ExitCode> {
    let out = options.out.clone().unwrap_or_else(|| {
        let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        repo_root().join(format!("runs/soak-{stamp}"))
    });
    std::fs::create_dir_all(&out)?;
    let profile = RobotProfile::from_file(repo_root().join("urdf/tutu.yaml")).map_err(anyhow::Error::msg)?;
    let envelope = profile.command_envelope.clone();
    let model = RobotModel::tutu();
    let clips = library_clips()?;
    let lease = DomainLease::acquire()?;
    let mut setup = NodeSetup::from_node_file(NodeFile::loopback("abot_soak"))?;
    setup.domain = lease.domain;
    let mut shell = Shell::start(&setup)?;
    let stop = shell.stop_flag();
    let node = &mut shell.node;
    let graph_dir = out.join("graph");
    let graph = launch_quietly(&options.config, &graph_dir, lease.domain)?;
    let now = Instant::now();
    let mut soak = Soak {
        start: now,
        stop,
        graph,
        run_dir: graph_dir,
        model,
        truth: Subscription::on(node, topics::GROUND_TRUTH, 64)?,
        states: Subscription::on(node, topics::BEHAVIOR_STATE, 64)?,
        bridge: Subscription::on(node, topics::BRIDGE_STATUS, 64)?,
        relayed: Subscription::on(node, topics::LOWSTATE, 512)?,
        robot: Subscription::on(node, topics::TUTU_LOWSTATE, 512)?,
        odom: Subscription::on(node, topics::ODOM, 64)?,
        skills: Publisher::on(node, topics::BEHAVIOR_COMMAND)?,
        cmd_vel: Publisher::on(node, topics::CMD_VEL)?,
        goals: Publisher::on(node, topics::GOAL_POSE)?,
        estop: Publisher::on(node, topics::ESTOP)?,
        right: Publisher::on(node, topics::SIM_RIGHT)?,
        righted: Vec::new(),
        state: None,
        state_at: now,
        state_since: now,
        watchdog: BridgeStatus::WATCHDOG_OK,
        watchdog_since: now,
        first_bridge: None,
        last_bridge: None,
        worst_jitter_p99_us: 0.0,
        worst_jitter_max_us: 0.0,
        odom_pose: None,
        in_fall: false,
        falls: Vec::new(),
        deliberate: None,
        last_truth: None,
        tipped_since: None,
        stranded: None,
        failed_stands: 0,
        worst_tilt_deg: 0.0,
        limits: LimitWorst::default(),
        violations: BTreeMap::new(),
        violations_down: BTreeMap::new(),
        pressed_while_limp: PressedWhileLimp::default(),
        violation_log: Vec::new(),
        states_checked: 0,
        action: String::new(),
        relayed_seq: None,
        relayed_gaps: 0,
        relayed_count: 0,
        robot_seq: None,
        robot_gaps: 0,
        robot_count: 0,
        recoveries: BTreeMap::new(),
        usage: Vec::new(),
        cpu_prev: BTreeMap::new(),
        next_sample: 0.0,
        sample_s: options.sample_s,
    };
    let result = run(&mut soak, &options, &clips, &envelope, &out);
    // SAFETY: SIGINT to the launcher we started.
    unsafe { libc::kill(soak.graph.id() as i32, libc::SIGINT) };
    let _ = soak.graph.wait();
    let (actions, findings) = match result {
        Ok(done) => done,
        Err(e) => {
            let _ = write_usage(&soak.usage, &out);
            return Err(e.context(format!("soak stopped at {:.1} s; its files are in {}", soak.t(), out.display())));
        }
    };
    report(&soak, &options, &actions, &findings, &out)
}

fn library_clips() -> Result<Vec<String>> {
    let index: serde_yaml::Value =
        serde_yaml::from_str(&std::fs::read_to_string(repo_root().join("motions/index.yaml"))?)?;
    let clips: Vec<String> = index
        .get("clips")
        .and_then(|c| c.as_sequence())
        .context("motions/index.yaml without clips")?
        .iter()
        .filter_map(|c| c.get("name").and_then(|n| n.as_str()).map(String::from))
        .collect();
    if clips.is_empty() {
        bail!("motions/index.yaml lists no clips");
    }
    Ok(clips)
}

type Findings = Vec<(f64, String, String)>;

/// The soak proper: waits for the graph, then acts until time is up.
fn run(
    soak: &mut Soak,
    options: &SoakOptions,
    clips: &[String],
    envelope: &CommandEnvelope,
    out: &Path,
) -> Result<(BTreeMap<String, u64>, Findings)> {
    if !soak.wait_for(60.0, |s| s.arbiter_state().is_some() && s.last_bridge.is_some())? {
        bail!("the graph did not come up within 60 s");
    }
    let mut rng = StdRng::seed_from_u64(options.seed);
    let mut actions: BTreeMap<String, u64> = BTreeMap::new();
    let mut findings = Vec::new();
    let mut log = std::io::BufWriter::new(std::fs::File::create(out.join("actions.csv"))?);
    writeln!(log, "t_s,action,state_before,state_after,outcome,detail")?;
    let end = options.minutes * 60.0;
    while soak.t() < end && !soak.interrupted() {
        if let Some(why) = soak.stranded.clone() {
            soak.right_by_hand(&why)?;
            writeln!(log, "{:.2},right_by_hand,-,-,ok,{}", soak.t(), why.replace([',', '\n'], ";"))?;
        }
        let before = soak.arbiter_state().map(String::from);
        let action = next_action(&mut rng, before.as_deref(), clips, envelope, options.faults);
        let t = soak.t();
        soak.action = action.label();
        let outcome = match soak.act(&action) {
            // Ctrl-C: the action in flight is not graded.
            Err(_) if soak.interrupted() => break,
            other => other?,
        };
        *actions.entry(action.label()).or_default() += 1;
        let after = soak.arbiter_state().unwrap_or("-").to_string();
        let text = match &outcome {
            Ok(()) => "ok".to_string(),
            Err(e) => e.replace([',', '\n'], ";"),
        };
        let detail = action.detail();
        writeln!(log, "{t:.2},{},{},{after},{text},{detail}", action.label(), before.as_deref().unwrap_or("-"))?;
        if let Err(e) = outcome {
            findings.push((t, action.label(), e));
        }
        eprint!(
            "\rsoak {:5.1}/{:.0} min: {} actions, {} findings, {} falls   ",
            t / 60.0,
            options.minutes,
            actions.values().sum::<u64>(),
            findings.len(),
            soak.falls.len()
        );
        let _ = std::io::stderr().flush();
    }
    eprintln!();
    soak.sample_usage();
    Ok((actions, findings))
}

fn write_usage(usage: &[Usage], out: &Path) -> Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(out.join("resources.csv"))?);
    writeln!(f, "t_s,node,pid,rss_mb,cpu_pct")?;
    for u in usage {
        writeln!(f, "{:.1},{},{},{:.2},{:.2}", u.t_s, u.node, u.pid, u.rss_mb, u.cpu_pct)?;
    }
    Ok(())
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

fn report(
    soak: &Soak,
    options: &SoakOptions,
    actions: &BTreeMap<String, u64>,
    findings: &Findings,
    out: &Path,
) -> Result<ExitCode> {
    write_usage(&soak.usage, out)?;
    let mut text = String::new();
    let mut line = |s: String| {
        println!("{s}");
        text.push_str(&s);
        text.push('\n');
    };
    let minutes = soak.t() / 60.0;
    line(format!(
        "soak: {minutes:.1} min of {} (seed {}, faults {}), {} cores of {}",
        options.config.display(),
        options.seed,
        if options.faults { "on" } else { "off" },
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        cpu_model()
    ));
    let total: u64 = actions.values().sum();
    let listed: Vec<String> = actions.iter().map(|(k, v)| format!("{k} {v}")).collect();
    line(format!("actions: {total} ({})", listed.join(", ")));
    line(format!("findings (refused or not carried out): {}", findings.len()));
    for (t, action, e) in findings.iter().take(20) {
        line(format!("  {t:8.1} s  {action}: {e}"));
    }
    let outside: Vec<&FallEvent> = soak.falls.iter().filter(|f| f.outside_recovery).collect();
    line(format!(
        "falls outside recovery: {} ; falls while the soak had put the robot down (e-stop, damp, lie_down, arbiter faulted): {} ; worst tilt {:.1} deg",
        outside.len(),
        soak.falls.len() - outside.len(),
        soak.worst_tilt_deg
    ));
    for f in &soak.falls {
        line(format!(
            "  {:8.1} s  state {} watchdog {} tilt {:.1} deg height {:.3} m{}",
            f.t_s,
            f.state,
            f.watchdog,
            f.tilt_deg,
            f.height_m,
            if f.outside_recovery { "  OUTSIDE RECOVERY" } else { "" }
        ));
    }
    let recoveries: Vec<String> = soak.recoveries.iter().map(|(k, v)| format!("{v}x {k}")).collect();
    line(format!(
        "arbiter fault responses entered: {}",
        if recoveries.is_empty() { "none".into() } else { recoveries.join("; ") }
    ));
    let l = &soak.limits;
    let violations: u64 = soak.violations.values().sum();
    let down: u64 = soak.violations_down.values().sum();
    line(format!(
        "limit violations in {} robot states on /motor_bridge/lowstate: {violations} {:?}; worst: position {:+.3} rad past a limit (slack {POSITION_SLACK_RAD}), velocity {:.2} of its limit, torque {:.2} of its limit",
        soak.states_checked, soak.violations, l.position_excess, l.velocity_ratio, l.torque_ratio
    ));
    line(format!(
        "  and {down} {:?} with the motors limp after a fall or a fault the soak caused (graded by the fall and the fault's response, not these)",
        soak.violations_down
    ));
    for (_, v) in soak.violation_log.iter().filter(|(down, _)| !down).take(10) {
        line(format!("  {v}"));
    }
    let mut csv = String::from(
        "t_s,limit,joint,value,limit_value,arbiter_state,bridge_watchdog,action,limp_after_fall_or_fault\n",
    );
    for (_, v) in &soak.violation_log {
        csv.push_str(v);
        csv.push('\n');
    }
    std::fs::write(out.join("violations.csv"), csv)?;
    let (Some(first), Some(last)) = (&soak.first_bridge, &soak.last_bridge) else { bail!("no bridge status seen") };
    let ticks = last.ticks - first.ticks;
    let overruns = last.overruns - first.overruns;
    line(format!(
        "bridge 200 Hz loop: {ticks} ticks, {overruns} deadline misses ({:.4} %), worst window jitter p99 {:.0} us, max {:.0} us",
        overruns as f64 / ticks.max(1) as f64 * 100.0,
        soak.worst_jitter_p99_us,
        soak.worst_jitter_max_us
    ));
    line(format!(
        "bridge clamps (commands it limited): position {}, torque {}, rate {}, velocity guard trips {}; commands rejected {}",
        last.position_clamps - first.position_clamps,
        last.torque_clamps - first.torque_clamps,
        last.rate_clamps - first.rate_clamps,
        last.velocity_guard_trips - first.velocity_guard_trips,
        last.commands_rejected - first.commands_rejected
    ));
    let pct = |a: u64, b: u64| a as f64 / (a + b).max(1) as f64 * 100.0;
    let misses = last.lowstate_misses - first.lowstate_misses;
    line(format!(
        "message loss: /tutu/lowstate at the soak's reader {} of {} ({:.2} %); robot states not relayed on /motor_bridge/lowstate {} of {} ({:.2} %); bridge ticks without a fresh robot state {misses} ({:.2} %)",
        soak.robot_gaps,
        soak.robot_gaps + soak.robot_count,
        pct(soak.robot_gaps, soak.robot_count),
        soak.relayed_gaps,
        soak.relayed_gaps + soak.relayed_count,
        pct(soak.relayed_gaps, soak.relayed_count),
        misses as f64 / ticks.max(1) as f64 * 100.0
    ));
    let warmup = (soak.t() * 0.1).min(60.0);
    let growth = rss_growth(&soak.usage, warmup);
    line(format!("resources per node (RSS first -> last sample, growth within one process life after {warmup:.0} s, CPU mean; 100 % = one core):"));
    let mut too_big = Vec::new();
    for (node, g) in &growth {
        let mine: Vec<&Usage> = soak.usage.iter().filter(|u| &u.node == node).collect();
        let cpu = abot_metrics::mean(mine.iter().map(|u| u.cpu_pct).filter(|c| c.is_finite()));
        let lives = mine.iter().map(|u| u.pid).collect::<std::collections::BTreeSet<_>>().len();
        line(format!(
            "  {node:<22} {:7.1} -> {:7.1} MB  growth {g:+6.1} MB  CPU {cpu:5.1} %  ({lives} process{})",
            mine.first().map_or(f64::NAN, |u| u.rss_mb),
            mine.last().map_or(f64::NAN, |u| u.rss_mb),
            if lives == 1 { "" } else { "es" }
        ));
        if *g > options.rss_growth_mb {
            too_big.push(node.clone());
        }
    }
    let plotted = std::process::Command::new(repo_root().join(".venv/bin/python"))
        .arg(repo_root().join("tools/plot_soak.py"))
        .arg(out.join("resources.csv"))
        .arg(out.join("actions.csv"))
        .arg(out.join("soak.png"))
        .status();
    match plotted {
        Ok(s) if s.success() => line(format!("plot: {}", out.join("soak.png").display())),
        other => line(format!("plot failed ({other:?}); the numbers are in {}", out.join("resources.csv").display())),
    }
    let mut failures = Vec::new();
    line(format!("righted by hand (/sim/right; a person's job on the real robot): {}", soak.righted.len()));
    for (t, why) in &soak.righted {
        line(format!("  at {:.1} min: {why}", t / 60.0));
    }
    if !outside.is_empty() {
        failures.push(format!("{} fall(s) outside recovery", outside.len()));
    }
    if violations > 0 {
        failures.push(format!("{violations} limit violation(s)"));
    }
    if !too_big.is_empty() {
        failures.push(format!("RSS grew more than {} MB: {}", options.rss_growth_mb, too_big.join(", ")));
    }
    if soak.interrupted() {
        line(format!("ended early at {minutes:.1} min: interrupted (SIGINT or SIGTERM)"));
    }
    line(match (failures.is_empty(), soak.interrupted()) {
        (true, false) => "PASS".into(),
        (true, true) => "INTERRUPTED: no failure so far".into(),
        (false, _) => format!("FAIL: {}", failures.join("; ")),
    });
    std::fs::write(out.join("summary.txt"), text)?;
    Ok(match (failures.is_empty(), soak.interrupted()) {
        (true, false) => ExitCode::SUCCESS,
        // 128 + SIGINT, as a shell reports an interrupted command.
        (true, true) => ExitCode::from(130),
        (false, _) => ExitCode::FAILURE,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn envelope() -> CommandEnvelope {
        RobotProfile::from_file(repo_root().join("urdf/tutu.yaml")).unwrap().command_envelope
    }

    #[test]
    fn the_operator_only_does_what_the_state_graph_allows_from_where_the_robot_is() {
        let envelope = envelope();
        let clips = vec!["bow".to_string(), "nod".to_string()];
        let mut rng = StdRng::seed_from_u64(3);
        for _ in 0..2000 {
            match next_action(&mut rng, Some("passive"), &clips, &envelope, true) {
                Action::Stand | Action::Estop(_) | Action::Idle(_) => {}
                other => panic!("from passive: {other:?}"),
            }
            match next_action(&mut rng, Some("locomotion"), &clips, &envelope, true) {
                Action::Play(_) | Action::Nav(_) | Action::Damp | Action::Idle(_) => panic!("from locomotion"),
                Action::Fault { during, .. } => assert_eq!(during, During::Walk),
                _ => {}
            }
            // Unknown, transitional or absent: wait.
            for state in [None, Some("stand_up"), Some("recovery"), Some("estop"), Some("tracking")] {
                assert_eq!(next_action(&mut rng, state, &clips, &envelope, true), Action::Idle(0.5));
            }
            // Commands inside the envelope; no faults when they are off.
            if let Action::Walk(list) | Action::Nav(list) =
                next_action(&mut rng, Some("stand"), &clips, &envelope, false)
            {
                for (c, s) in list {
                    assert!(c.is_none_or(|c| envelope.extent(&c) <= 1.0) && (1.0..4.0).contains(&s));
                }
            }
            assert!(!matches!(next_action(&mut rng, Some("stand"), &clips, &envelope, false), Action::Fault { .. }));
        }
        // The same seed, the same soak.
        let a: Vec<Action> = {
            let mut r = StdRng::seed_from_u64(9);
            (0..50).map(|_| next_action(&mut r, Some("stand"), &clips, &envelope, true)).collect()
        };
        let mut r = StdRng::seed_from_u64(9);
        assert!(a.iter().all(|x| *x == next_action(&mut r, Some("stand"), &clips, &envelope, true)));
    }

    #[test]
    fn limits_count_a_joint_past_its_range_too_fast_or_too_strong_and_nan() {
        let model = RobotModel::tutu();
        let mut state = LowState::default();
        let nominal = model.nominal_pose();
        for (m, q) in state.motor_state.iter_mut().zip(&nominal) {
            m.q = *q;
        }
        assert!(LimitWorst::of(&model, &state).violations().is_empty());
        let calf = model.joint_index("FR_calf_joint").unwrap();
        let (upper, velocity, effort) = {
            let l = model.limits(calf);
            (l.upper, l.velocity, l.effort)
        };
        state.motor_state[calf].q = upper + POSITION_SLACK_RAD / 2.0;
        assert!(LimitWorst::of(&model, &state).violations().is_empty(), "within the slack");
        state.motor_state[calf].q = upper + 2.0 * POSITION_SLACK_RAD;
        assert_eq!(LimitWorst::of(&model, &state).violations(), ["position"]);
        state.motor_state[calf].q = nominal[calf];
        state.motor_state[calf].dq = -1.1 * velocity;
        state.motor_state[calf].tau_est = 1.2 * effort;
        assert_eq!(LimitWorst::of(&model, &state).violations(), ["velocity", "torque"]);
        state.motor_state[calf].dq = f64::NAN;
        state.motor_state[calf].tau_est = 0.0;
        assert_eq!(LimitWorst::of(&model, &state).violations(), ["non-finite"]);
    }

    #[test]
    fn a_joint_pressed_past_its_range_while_limp_is_excused_until_it_is_back_inside() {
        let model = RobotModel::tutu();
        let mut state = LowState::default();
        for (m, q) in state.motor_state.iter_mut().zip(model.nominal_pose()) {
            m.q = q;
        }
        let calf = model.joint_index("RL_calf_joint").unwrap();
        let thigh = model.joint_index("FR_thigh_joint").unwrap();
        let (lower, thigh_upper) = (model.limits(calf).lower, model.limits(thigh).upper);
        let mut pressed = PressedWhileLimp::default();
        // Driven and past its range: not excused.
        state.motor_state[calf].q = lower - 2.0 * POSITION_SLACK_RAD;
        assert!(!pressed.carried_over(&model, &state, false));
        // Pressed there while limp, then taken over by a driven fold: excused while it is brought back.
        assert!(pressed.carried_over(&model, &state, true));
        state.motor_state[calf].q = lower - 1.5 * POSITION_SLACK_RAD;
        assert!(pressed.carried_over(&model, &state, false));
        // Another joint driven past its range meanwhile is the fold's own.
        state.motor_state[thigh].q = thigh_upper + 2.0 * POSITION_SLACK_RAD;
        assert!(!pressed.carried_over(&model, &state, false));
        state.motor_state[thigh].q = thigh_upper;
        // Back inside once: past it again counts.
        state.motor_state[calf].q = lower;
        assert!(pressed.carried_over(&model, &state, false));
        state.motor_state[calf].q = lower - 2.0 * POSITION_SLACK_RAD;
        assert!(!pressed.carried_over(&model, &state, false));
    }

    #[test]
    fn rss_growth_is_measured_within_each_process_life_after_its_warmup() {
        let u = |t_s: f64, pid: u32, rss_mb: f64| Usage { t_s, node: "arbiter".into(), pid, rss_mb, cpu_pct: 1.0 };
        // A first life that grows 30 MB after warm-up (its first 10 MB are warm-up), then a
        // restarted one, smaller, that is flat.
        let samples = vec![
            u(0.0, 1, 10.0),
            u(5.0, 1, 20.0),
            u(10.0, 1, 30.0),
            u(20.0, 1, 50.0),
            u(25.0, 2, 8.0),
            u(40.0, 2, 8.0),
        ];
        let growth = rss_growth(&samples, 5.0);
        assert_eq!(growth["arbiter"], 30.0);
        // A life shorter than the warm-up says nothing.
        assert!(rss_growth(&samples[..1], 5.0).is_empty());
    }
}
