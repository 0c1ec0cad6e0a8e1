//! The arbiter core on scripted inputs: the graph from YAML, skills, guards, e-stop latch, command
//! scheduling, and the posture behaviours' targets.

use abot_msgs::abot_msgs::msg::{BehaviorCommand, LowState};
use abot_robot::RobotModel;
use abot_runtime::time::{to_ros_time, Nanos};
use behavior_arbiter::{min_jerk, ArbiterConfig, ArbiterCore, GraphSpec};

const GRAPH: &str = r#"
initial: passive
estop_state: estop
estop_reset_skill: estop_reset
poses:
  lying: {hip: 0.0, thigh: 1.2, calf: -2.7}
states:
  passive:  {behavior: damping}
  stand_up: {behavior: move_to, pose: nominal, duration_s: 2.0, next: stand}
  stand:    {behavior: hold, pose: nominal}
  lie_down: {behavior: move_to, pose: lying, duration_s: 2.0, next: passive}
  damp:     {behavior: damping}
  estop:    {behavior: damping}
skills:
  stand:       {to: stand_up, from: [passive, damp, lie_down]}
  lie_down:    {to: lie_down, from: [stand, stand_up]}
  damp:        {to: damp, from: [any]}
  estop_reset: {to: passive, from: [estop]}
"#;

const MS: Nanos = 1_000_000;

fn graph(yaml: &str) -> GraphSpec {
    serde_yaml::from_str(yaml).unwrap()
}

fn arbiter() -> ArbiterCore {
    ArbiterCore::new(RobotModel::tutu(), graph(GRAPH), ArbiterConfig::default()).unwrap()
}

/// Robot state lying folded, in URDF order, stamped `t`.
fn lying_state(t: Nanos) -> LowState {
    let model = RobotModel::tutu();
    let mut s = LowState::default();
    s.header.stamp = to_ros_time(t);
    for leg in model.legs() {
        s.motor_state[leg.joints[1]].q = 1.2;
        s.motor_state[leg.joints[2]].q = -2.65;
    }
    s
}

fn command(skill: &str, at: Nanos) -> BehaviorCommand {
    let mut c = BehaviorCommand { skill: skill.into(), ..Default::default() };
    c.header.stamp = to_ros_time(at);
    c
}

/// Runs ticks of 20 ms from `from` to `to` (inclusive), feeding a fresh state each tick.
fn run(a: &mut ArbiterCore, from: Nanos, to: Nanos) {
    let mut t = from;
    while t <= to {
        a.on_lowstate(lying_state(t), t);
        a.step(t);
        t += 20 * MS;
    }
}

#[test]
fn stand_moves_from_the_measured_pose_to_nominal_and_then_holds() {
    let model = RobotModel::tutu();
    let mut a = arbiter();
    a.on_lowstate(lying_state(0), 0);
    a.on_command(command("stand", 0));
    let first = a.step(0);
    assert!(first.changed);
    assert_eq!(a.state(), "stand_up");
    let t0 = first.targets.unwrap();
    // Starts exactly where the robot is: no jump.
    let calf = model.joint_index("FL_calf_joint").unwrap();
    assert!((t0.q[calf] - -2.65).abs() < 1e-12);
    assert!(t0.tau_ff.iter().all(|&t| t.abs() < 1e-12), "no weight on the feet yet");
    run(&mut a, 20 * MS, 1980 * MS);
    assert_eq!(a.state(), "stand_up");
    a.on_lowstate(lying_state(2000 * MS), 2000 * MS);
    let done = a.step(2000 * MS);
    assert_eq!(a.state(), "stand");
    let hold = done.targets.unwrap();
    assert_eq!(hold.q, model.nominal_pose());
    assert!(hold.kp.iter().all(|&k| k == 40.0));
    // Holding carries the weight: calf torques are substantial.
    assert!(hold.tau_ff[calf].abs() > 1.0, "{}", hold.tau_ff[calf]);
    assert_eq!(hold.source, "stand");
}

#[test]
fn unknown_and_disallowed_skills_are_rejected_with_reasons() {
    let mut a = arbiter();
    a.on_lowstate(lying_state(0), 0);
    a.on_command(command("moonwalk", 0));
    a.step(0);
    let s = a.behavior_state(0);
    assert!(!s.last_command_accepted);
    assert!(s.reason.contains("unknown skill `moonwalk`") && s.reason.contains("stand"), "{}", s.reason);
    assert_eq!(a.state(), "passive");
    a.on_command(command("lie_down", 0));
    a.step(20 * MS);
    let s = a.behavior_state(20 * MS);
    assert!(!s.last_command_accepted && s.reason.contains("not allowed in state `passive`"), "{}", s.reason);
}

#[test]
fn estop_latches_until_reset_and_refuses_everything_else() {
    let mut a = arbiter();
    a.on_lowstate(lying_state(0), 0);
    a.on_command(command("stand", 0));
    a.step(0);
    a.on_estop(true);
    let out = a.step(20 * MS);
    assert_eq!(a.state(), "estop");
    assert!(out.targets.unwrap().kp.iter().all(|&k| k == 0.0));
    for skill in ["stand", "damp"] {
        a.on_command(command(skill, 0));
        a.step(40 * MS);
        let s = a.behavior_state(40 * MS);
        assert!(!s.last_command_accepted && s.estop_latched && s.reason.contains("e-stop"), "{skill}: {}", s.reason);
        assert_eq!(a.state(), "estop");
    }
    a.on_command(command("estop_reset", 0));
    a.step(60 * MS);
    assert_eq!(a.state(), "passive");
    assert!(!a.behavior_state(60 * MS).estop_latched);
}

#[test]
fn a_new_command_interrupts_the_running_one() {
    let mut a = arbiter();
    a.on_lowstate(lying_state(0), 0);
    a.on_command(command("stand", 0));
    run(&mut a, 0, 500 * MS);
    a.on_command(command("lie_down", 0));
    a.step(520 * MS);
    assert_eq!(a.state(), "lie_down");
    run(&mut a, 540 * MS, 2600 * MS);
    assert_eq!(a.state(), "passive", "lie_down ends in passive");
}

#[test]
fn commands_take_effect_at_their_stamp() {
    let mut a = arbiter();
    a.on_command(command("stand", 100 * MS));
    run(&mut a, 0, 80 * MS);
    assert_eq!(a.state(), "passive");
    run(&mut a, 100 * MS, 100 * MS);
    assert_eq!(a.state(), "stand_up");
}

#[test]
fn without_fresh_robot_state_there_are_no_targets() {
    let mut a = arbiter();
    assert!(a.step(0).targets.is_none(), "no state yet");
    a.on_lowstate(lying_state(0), 0);
    assert!(a.step(20 * MS).targets.is_some());
    assert!(a.step(200 * MS).targets.is_none(), "state 200 ms old");
    // Staleness is judged by arrival on the arbiter's clock, not by the robot's own stamps.
    a.on_lowstate(lying_state(0), 300 * MS);
    assert!(a.step(320 * MS).targets.is_some(), "fresh arrival of a robot-stamped state");
}

#[test]
fn min_jerk_starts_and_ends_at_rest() {
    assert_eq!(min_jerk(0.0), (0.0, 0.0));
    assert_eq!(min_jerk(1.0), (1.0, 0.0));
    assert_eq!(min_jerk(0.5).0, 0.5);
    assert_eq!(min_jerk(7.0), (1.0, 0.0), "clamped");
    let h = 1e-6;
    let numeric = (min_jerk(0.3 + h).0 - min_jerk(0.3 - h).0) / (2.0 * h);
    assert!((numeric - min_jerk(0.3).1).abs() < 1e-6);
}

#[test]
fn a_bad_graph_is_refused_naming_the_problem() {
    for (from, to, why) in [
        ("next: stand}", "next: standing}", "unknown state `standing`"),
        ("{to: stand_up, from: [passive", "{to: stand_up, from: [pasive", "unknown state `pasive`"),
        ("pose: lying, duration_s", "pose: sitting, duration_s", "unknown pose `sitting`"),
        ("{behavior: hold, pose: nominal}", "{behavior: hover}", "unknown behavior `hover`"),
        ("{behavior: hold, pose: nominal}", "{behavior: hold}", "needs a `pose`"),
        ("duration_s: 2.0, next: stand}", "duration_s: 0.0, next: stand}", "duration_s must be > 0"),
        ("initial: passive", "initial: flying", "initial names unknown state `flying`"),
    ] {
        let yaml = GRAPH.replacen(from, to, 1);
        assert_ne!(yaml, GRAPH, "pattern {from}");
        let error = ArbiterCore::new(RobotModel::tutu(), graph(&yaml), ArbiterConfig::default()).unwrap_err();
        assert!(error.to_string().contains(why), "{error}");
    }
    // Unknown keys are a YAML error, not silently ignored.
    assert!(serde_yaml::from_str::<GraphSpec>(&GRAPH.replace("next: passive", "nxt: passive")).is_err());
}

#[test]
fn a_move_commanded_before_any_robot_state_starts_when_the_state_arrives() {
    let model = RobotModel::tutu();
    let mut a = arbiter();
    a.on_command(command("stand", 0));
    for k in 0..150 {
        assert!(a.step(k * 20 * MS).targets.is_none());
    }
    assert_eq!(a.state(), "stand_up");
    // Three seconds later the robot reports in: the move starts from where it is, not at its end.
    a.on_lowstate(lying_state(3000 * MS), 3000 * MS);
    let first = a.step(3000 * MS).targets.unwrap();
    let calf = model.joint_index("RR_calf_joint").unwrap();
    assert!((first.q[calf] - -2.65).abs() < 1e-12, "{}", first.q[calf]);
    assert_eq!(a.state(), "stand_up");
}
