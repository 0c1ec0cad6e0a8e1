//! The bridge's `go2` backend against "a Go2" (launch_configs/sim_go2.yaml): the sim speaks
//! Unitree's low-level interface (unitree_go LowState on rt/lowstate, LowCmd on rt/lowcmd, each
//! command's CRC checked as the robot checks it), and the whole graph stands and walks through it,
//! graded on the sim's ground truth; and it stays off the motors while another controller
//! publishes on the robot's rt/lowcmd.

use std::time::Duration;

use abot_integration::graph::{start_walking, Truth};
use abot_metrics::{mean, worst_tilt};
use abot_msgs::abot_msgs::msg::LowCmd;
use abot_msgs::topics;
use abot_runtime::time::Nanos;
use motor_bridge::unitree_go::{lowcmd_crc, Go2Protocol, HEAD, LEG_MOTORS, LOWLEVEL, MOTOR_SERVO};

const CONFIG: &str = "launch_configs/sim_go2.yaml";
const SEC: Nanos = 1_000_000_000;

#[test]
fn a_go2_stands_and_walks_at_the_commanded_speed_through_the_go2_backend() {
    let (mut graph, mut obs) = start_walking(CONFIG);
    let mut lowcmd = obs.subscription(topics::GO2_LOWCMD);
    // Standing still so far: the runner has had no velocity yet.
    let standing: Vec<Truth> = obs.truth.iter().rev().take(100).copied().collect();
    let height = mean(standing.iter().map(|t| t.position.z));
    println!("standing through the go2 backend: base at {height:.3} m");
    assert!(height > 0.25, "not standing: base at {height:.3} m\n{}", graph.dump());
    let start = obs.sim_time();
    obs.drive(0.5, 0.0, 0.0, start + 8 * SEC, Duration::from_secs(180));
    let window: Vec<Truth> = obs.truth.iter().filter(|t| t.time >= start + 2 * SEC).copied().collect();
    let vx = mean(window.iter().map(|t| t.velocity_body.x));
    let tilt = worst_tilt(&window);
    println!("commanded 0.5 m/s -> {vx:.3} m/s over 6 s, worst tilt {tilt:.1} deg");
    assert!((vx - 0.5).abs() < 0.05, "forward speed {vx:.3} for 0.5\n{}", graph.dump());
    assert!(tilt < 15.0, "tilted {tilt:.1} deg");

    // What went to the robot: low-level frames with Unitree's CRC, the legs in servo mode.
    let commands: Vec<_> = std::iter::from_fn(|| lowcmd.try_take()).collect();
    assert!(!commands.is_empty(), "no rt/lowcmd heard");
    for c in &commands {
        assert_eq!((c.head, c.level_flag), (HEAD, LOWLEVEL));
        assert_eq!(c.crc, lowcmd_crc(c), "a command with a wrong CRC");
        assert!(c.motor_cmd[..LEG_MOTORS].iter().all(|m| m.mode == MOTOR_SERVO));
    }
    let status = obs.status.clone().expect("bridge status");
    let state_input = status.inputs.iter().find(|i| i.topic == topics::GO2_LOWSTATE.name).expect("rt/lowstate input");
    println!("{} commands checked; bridge input {state_input:?}", commands.len());
    assert_eq!(state_input.rejected, 0, "robot states refused");

    // Another controller on the robot's rt/lowcmd (a second stack, the robot's own sport mode):
    // the bridge stops driving the motors and says why. (A signed passive command, which the sim
    // takes for stale: it answers no state of its own.)
    let mut foreign = obs.publisher(topics::GO2_LOWCMD);
    let protocol = Go2Protocol { foot_names: vec![], foot_force_n_per_count: 1.0 };
    let passive = protocol.command(&LowCmd { mode: LowCmd::MODE_PASSIVE, ..Default::default() });
    let silenced = obs.wait_until(Duration::from_secs(20), |o| {
        foreign.publish(passive.clone());
        o.status.as_ref().is_some_and(|s| s.watchdog_reason.contains("another controller"))
    });
    let reason = obs.status.as_ref().map(|s| s.watchdog_reason.clone()).unwrap_or_default();
    println!("with a second writer on rt/lowcmd: {reason}");
    assert!(silenced, "the bridge went on driving the motors beside another controller\n{}", graph.dump());
    assert!(graph.stop(), "{}", graph.dump());
    let sim_summary = graph.output.iter().find(|l| l.contains("refused (Go2 protocol)")).cloned().unwrap_or_default();
    println!("sim: {sim_summary}");
    assert!(sim_summary.contains(" 0 refused (Go2 protocol)"), "the sim refused commands: {sim_summary}");
}
