//! Chaos on the lockstep walking graph (launch_configs/sim_walk.yaml, whose arbiter and runner the
//! launcher restarts on failure): the arbiter and the locomotion runner are killed (SIGKILL) or
//! stopped and continued (SIGSTOP, SIGCONT) at seeded random moments while the robot stands and
//! while it walks, and stopped for longer than a DDS lease while it walks (the node exits once
//! continued, and is restarted). After each fault the graph must recover the way the design says:
//! a runner fault with the robot upright leaves it standing; losing the arbiter damps it (the
//! bridge's watchdog), and the arbiter that comes back (restarted or continued) finishes the
//! recovery and stands the robot up again on `stand`; the faulted node takes up its place (the next
//! walk walks).
//!
//! `ABOT_CHAOS_ROUNDS` (default 1) repeats the whole set of faults with new moments: the long
//! version for a benchmark run.

use std::time::Duration;

use abot_integration::graph::{stand_again, start_standing, GraphRun, Observer};
use abot_msgs::abot_msgs::msg::LowCmd;
use abot_robot::RobotModel;
use abot_runtime::time::{from_ros_time, Nanos};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

const CONFIG: &str = "launch_configs/sim_walk.yaml";
const SEC: Nanos = 1_000_000_000;
const WALL: Duration = Duration::from_secs(120);
const ARBITER: &str = "behavior_arbiter";
const RUNNER: &str = "perceptive_locomotion";

/// A stop longer than a DDS lease (2.5 s).
const LONG_STOP: Duration = Duration::from_millis(3000);

#[derive(Debug, Clone, Copy)]
enum Fault {
    Kill,
    /// Stopped for this long (wall time), then continued.
    Stop(Duration),
}

impl Fault {
    /// Whether the node is gone after it and the launcher must restart it: killed, or stopped for
    /// longer than its DDS survives (it exits once continued).
    fn ends_the_node(self) -> bool {
        match self {
            Fault::Kill => true,
            Fault::Stop(pause) => pause > abot_runtime::dds::LONGEST_PAUSE,
        }
    }
}

fn is_damping(cmd: &LowCmd) -> bool {
    cmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.kd > 0.0)
}

fn latest_state_since(obs: &Observer, t: Nanos) -> Vec<String> {
    let mut seen: Vec<String> = Vec::new();
    for s in obs.states.iter().filter(|s| from_ros_time(&s.header.stamp) >= t) {
        if seen.last() != Some(&s.state) {
            seen.push(s.state.clone());
        }
    }
    seen
}

/// The farthest any joint went past its URDF limit (rad; negative: inside) in the robot states of
/// /lowstate (the URDF's joint order) while the arbiter folded the robot (`recovery_fold`) since
/// `t`: the fold is driven, not limp, so it must keep every joint inside its range.
fn worst_fold_overtravel(obs: &Observer, model: &RobotModel, t: Nanos) -> f64 {
    let states: Vec<_> = obs.states.iter().filter(|s| from_ros_time(&s.header.stamp) >= t).collect();
    let folding: Vec<(Nanos, Nanos)> = states
        .iter()
        .enumerate()
        .filter(|(_, s)| s.state == "recovery_fold")
        .map(|(k, s)| {
            let end = states.get(k + 1).map_or(Nanos::MAX, |n| from_ros_time(&n.header.stamp));
            (from_ros_time(&s.header.stamp), end)
        })
        .collect();
    let mut worst = f64::NEG_INFINITY;
    for state in &obs.lowstates {
        let stamp = from_ros_time(&state.header.stamp);
        if folding.iter().any(|&(from, to)| stamp >= from && stamp < to) {
            for (j, m) in state.motor_state.iter().enumerate().take(model.num_joints()) {
                worst = worst.max(model.limits(j).position_excess(m.q));
            }
        }
    }
    worst
}

/// Walks on /cmd_vel until the arbiter forwards the runner and the robot has moved.
fn walk(graph: &mut GraphRun, obs: &mut Observer, seconds: f64) {
    // A runner that was restarted must have its /cmd_vel reader matched to our writer first (in
    // lockstep a 2 s walk is a fraction of a second of wall time, less than discovery takes).
    let matched = |o: &Observer| {
        o.locomotion.as_ref().is_some_and(|s| {
            from_ros_time(&s.header.stamp) > o.sim_time() - SEC / 2
                && s.inputs.iter().any(|i| i.topic == abot_msgs::topics::CMD_VEL.name && i.writers >= 1)
        })
    };
    assert!(obs.wait_until(WALL, matched), "the runner never matched our /cmd_vel\n{}", graph.dump());
    let start = obs.sim_time();
    let x0 = obs.truth.last().unwrap().position;
    obs.drive(0.4, 0.0, 0.0, start + (seconds * 1e9) as Nanos, WALL);
    let moved = (obs.truth.last().unwrap().position - x0).xy().norm();
    assert!(
        obs.state() == "locomotion" && moved > 0.2,
        "did not walk: `{}`, {moved:.2} m\n{}",
        obs.state(),
        graph.dump()
    );
}

#[test]
fn killed_and_stopped_nodes_leave_the_robot_safe_and_take_up_their_place() {
    let rounds: u64 = std::env::var("ABOT_CHAOS_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
    let mut rng = StdRng::seed_from_u64(7);
    let model = RobotModel::tutu();
    let (mut graph, mut obs) = start_standing(CONFIG);
    // Per node (runner, arbiter): the faults after which the launcher must restart it.
    let mut ended = [0usize; 2];
    let mut outcomes = Vec::new();
    for round in 0..rounds {
        let mut cases = Vec::new();
        for node in [RUNNER, ARBITER] {
            for fault in [Fault::Kill, Fault::Stop(Duration::from_millis(rng.random_range(300..1500)))] {
                for walking in [false, true] {
                    cases.push((node, fault, walking));
                }
            }
            // Stopped for longer than DDS survives: the node exits once continued, and is restarted.
            cases.push((node, Fault::Stop(LONG_STOP), true));
        }
        // A seeded order, so faults meet the graph in every kind of aftermath.
        for k in (1..cases.len()).rev() {
            cases.swap(k, rng.random_range(0..=k));
        }
        for (node, fault, walking) in cases {
            stand_again(&mut graph, &mut obs, WALL);
            // The faulted node must have taken up its place: the runner walks, the arbiter commands.
            let delay = rng.random_range(0.3..1.5);
            if walking {
                walk(&mut graph, &mut obs, 2.0 + delay);
            } else {
                obs.wait_sim_time(obs.sim_time() + (delay * 1e9) as Nanos, WALL);
            }
            let at = obs.sim_time();
            let before = obs.lowcmds.last().map_or(0, |c| c.seq);
            match fault {
                Fault::Kill => graph.kill_node(node),
                Fault::Stop(pause) => {
                    graph.signal_node(node, libc::SIGSTOP);
                    // The rest of the graph runs on meanwhile (lockstep waits are bounded).
                    let until = std::time::Instant::now() + pause;
                    while std::time::Instant::now() < until {
                        obs.poll();
                        std::thread::sleep(Duration::from_millis(10));
                    }
                    graph.signal_node(node, libc::SIGCONT);
                }
            }
            if fault.ends_the_node() {
                ended[usize::from(node == ARBITER)] += 1;
            }
            obs.wait_sim_time(obs.sim_time() + 3 * SEC, WALL);
            if node == ARBITER {
                // The arbiter that comes back (a restart takes wall time; lockstep runs faster than
                // real time) finishes the recovery: passive, until `stand`.
                let recovered = |o: &Observer| latest_state_since(o, at).iter().any(|s| s == "passive");
                assert!(obs.wait_until(WALL, recovered), "no recovery after {fault:?} {node}\n{}", graph.dump());
            }
            let after: Vec<_> = obs.truth.iter().filter(|t| t.time >= at).copied().collect();
            let worst = abot_metrics::worst_tilt(&after);
            let damped = obs.lowcmds.iter().any(|c| c.seq > before && is_damping(c));
            let states = latest_state_since(&obs, at);
            let overtravel = worst_fold_overtravel(&obs, &model, at);
            let line = format!(
                "round {round}: {fault:?} {node} while {}: states {states:?}, worst tilt {worst:.1} deg, damped {damped}, fold overtravel {overtravel:+.3} rad",
                if walking { "walking" } else { "standing" }
            );
            println!("{line}");
            if node == RUNNER {
                // Only the runner failed: an upright robot stands, and never goes down.
                assert!(!damped && worst < 25.0, "{line}\n{}", graph.dump());
                assert!(!states.iter().any(|s| s.starts_with("recovery") || s == "passive"), "{line}");
                // Killed (or stopped beyond its lease) while walking: its output went stale, so the
                // arbiter stepped the robot to a stop (`brake`) and stood it. (A short stop in lockstep may not: the arbiter's bounded
                // wait for the runner slows sim time down, and the runner can be back within the
                // stale bound.)
                if walking && fault.ends_the_node() {
                    assert!(states.iter().skip_while(|s| *s != "brake").any(|s| s == "stand"), "{line}");
                }
            } else {
                // The arbiter lost: the bridge damped, and the arbiter that came back finishes the
                // recovery (the graph's `resume`: fold, passive) instead of starting passive.
                assert!(damped && states.iter().any(|s| s.starts_with("recovery")), "{line}");
                // The fold is driven: it keeps the joints in their range (the soak's slack for
                // MuJoCo's soft limits).
                assert!(overtravel <= abot_metrics::POSITION_SLACK_RAD, "{line}");
            }
            outcomes.push(line);
        }
    }
    stand_again(&mut graph, &mut obs, WALL);
    walk(&mut graph, &mut obs, 2.0);
    assert_eq!(graph.restarts_of(RUNNER), ended[0], "every killed or long-stopped runner restarted\n{}", graph.dump());
    assert_eq!(
        graph.restarts_of(ARBITER),
        ended[1],
        "every killed or long-stopped arbiter restarted\n{}",
        graph.dump()
    );
    println!(
        "{} faults, {} runner and {} arbiter restarts: the robot stood and walked again after each",
        outcomes.len(),
        ended[0],
        ended[1]
    );
    assert!(graph.stop(), "{}", graph.dump());
}
