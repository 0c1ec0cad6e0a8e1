//! Locomotion through DDS in lockstep (launch_configs/sim_walk.yaml): a navigation stack's view of
//! the robot. `/cmd_vel` and `/goal_pose` in, graded on the sim's ground truth, which no node of
//! the graph reads.

use std::sync::Mutex;
use std::time::Duration;

use abot_integration::graph::{GraphRun, Observer, Truth};
use abot_msgs::abot_msgs::msg::LowCmd;
use abot_runtime::time::Nanos;

const CONFIG: &str = "launch_configs/sim_walk.yaml";
const SEC: Nanos = 1_000_000_000;
const WALL: Duration = Duration::from_secs(180);

/// Graphs run one at a time: two lockstep sims on two cores would only slow each other down.
static SERIAL: Mutex<()> = Mutex::new(());

/// Starts the walking graph, stands the robot up and switches to locomotion.
fn walking() -> (GraphRun, Observer) {
    let mut graph = GraphRun::start(CONFIG);
    let mut obs = Observer::new(graph.lease.domain);
    assert!(obs.wait_until(Duration::from_secs(60), |o| !o.states.is_empty() && o.sim_time() > 0), "{}", graph.dump());
    std::thread::sleep(Duration::from_millis(300));
    obs.poll();
    let at = obs.sim_time() + 100_000_000;
    obs.command("stand", at);
    obs.wait_sim_time(at + 3 * SEC, WALL);
    obs.command("walk", 0);
    assert!(
        obs.wait_until(Duration::from_secs(20), |o| o.states.last().is_some_and(|s| s.state == "locomotion")),
        "not walking: {:?}\n{}",
        obs.states.last(),
        graph.dump()
    );
    (graph, obs)
}

fn since(obs: &Observer, from: Nanos) -> Vec<Truth> {
    obs.truth.iter().filter(|t| t.time >= from).copied().collect()
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    sum / n.max(1) as f64
}

fn worst_tilt(truth: &[Truth]) -> f64 {
    truth.iter().map(|t| t.tilt_deg).fold(0.0, f64::max)
}

/// Drives `(vx, vy, wz)` for 10 s and grades the last 8 s (the first 2 s are acceleration).
fn grade_velocity(vx: f64, vy: f64, wz: f64) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(vx, vy, wz, start + 10 * SEC, WALL);
    let window = since(&obs, start + 2 * SEC);
    let measured_vx = mean(window.iter().map(|t| t.velocity_body.x));
    let measured_vy = mean(window.iter().map(|t| t.velocity_body.y));
    let measured_wz = mean(window.iter().map(|t| t.yaw_rate));
    // The estimator's error against ground truth, matched by stamp.
    let truth_at = |stamp: Nanos| window.iter().find(|t| t.time == stamp);
    let errors: Vec<f64> = obs
        .odometry
        .iter()
        .filter_map(|o| {
            let t = truth_at(abot_runtime::time::from_ros_time(&o.header.stamp))?;
            let v = &o.twist.twist.linear;
            Some(((v.x - t.velocity_body.x).powi(2) + (v.y - t.velocity_body.y).powi(2)).sqrt())
        })
        .collect();
    let tilt = worst_tilt(&window);
    println!(
        "commanded ({vx:.2}, {vy:.2}, {wz:.2}) -> achieved ({measured_vx:.3}, {measured_vy:.3}, {measured_wz:.3}) \
         [m/s, m/s, rad/s] over 8 s; worst tilt {tilt:.1} deg; estimator |v| error mean {:.3} m/s over {} samples",
        mean(errors.iter().copied()),
        errors.len()
    );
    let status = obs.locomotion.clone().expect("locomotion status");
    println!("runner: {status:?}");
    print_transitions(&obs);
    assert!(!errors.is_empty(), "no /odom matched to ground truth");
    assert!((measured_vx - vx).abs() < 0.05, "forward speed {measured_vx:.3} for {vx}");
    assert!((measured_vy - vy).abs() < 0.05, "lateral speed {measured_vy:.3} for {vy}");
    assert!((measured_wz - wz).abs() < 0.05, "yaw rate {measured_wz:.3} for {wz}");
    assert!(tilt < 15.0, "tilted {tilt:.1} deg");
    assert!(graph.stop(), "{}", graph.dump());
}

#[test]
fn walks_forward_at_the_commanded_half_metre_per_second() {
    grade_velocity(0.5, 0.0, 0.0);
}

#[test]
fn walks_sideways_at_the_commanded_speed() {
    grade_velocity(0.0, 0.2, 0.0);
}

#[test]
fn turns_at_the_commanded_yaw_rate() {
    grade_velocity(0.0, 0.0, 0.5);
}

/// The arbiter's state changes, for the log.
fn print_transitions(obs: &Observer) {
    let mut last = String::new();
    for s in &obs.states {
        let line = format!("{} ({})", s.state, s.reason);
        if line != last {
            println!("  t={:.2} {line}", abot_runtime::time::from_ros_time(&s.header.stamp) as f64 / 1e9);
            last = line;
        }
    }
}

#[allow(dead_code)]
fn is_damping(cmd: &LowCmd) -> bool {
    cmd.mode == LowCmd::MODE_SERVO && cmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.kd > 0.0)
}

/// Tuning aid, not a check: `ABOT_DRIVE="vx vy wz seconds" cargo test --release -p abot-integration
/// --test locomotion trace -- --ignored --nocapture` prints the ground-truth trajectory.
#[test]
#[ignore]
fn trace() {
    let drive = std::env::var("ABOT_DRIVE").unwrap_or("0.3 0 0 4".into());
    let v: Vec<f64> = drive.split_whitespace().map(|x| x.parse().unwrap()).collect();
    let (mut graph, mut obs) = walking();
    let start = obs.sim_time();
    obs.drive(v[0], v[1], v[2], start + (v[3] * 1e9) as Nanos, WALL);
    for t in since(&obs, start).iter().step_by(10) {
        println!(
            "t={:.2} pos=({:.3},{:.3},{:.3}) tilt={:.1} yaw={:.2} v=({:.2},{:.2}) wz={:.2}",
            t.time as f64 / 1e9,
            t.position.x,
            t.position.y,
            t.position.z,
            t.tilt_deg,
            t.yaw,
            t.velocity_body.x,
            t.velocity_body.y,
            t.yaw_rate
        );
    }
    print_transitions(&obs);
    graph.stop();
}
