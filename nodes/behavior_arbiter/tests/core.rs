//! The arbiter core on scripted inputs: the graph from YAML, skills, guards, e-stop latch, command
//! scheduling, and the posture behaviours' targets.

use abot_msgs::abot_msgs::msg::{BehaviorCommand, LowState};
use abot_msgs::time::{to_ros_time, Nanos};
use abot_msgs::topics;
use abot_robot::RobotModel;
use behavior_arbiter::{min_jerk, ArbiterConfig, ArbiterCore, GraphSpec};

const GRAPH: &str = r#"
initial: passive
estop_state: estop
estop_reset_skill: estop_reset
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
        // The robot's poses are its profile's; a graph adds poses but may not redefine them.
        (
            "states:",
            "poses:\n  lying: {hip: 0.0, thigh: 1.0, calf: -2.0}\nstates:",
            "pose `lying` is the robot profile's",
        ),
        (
            "states:",
            "poses:\n  reach: {hip: 0.0, thigh: 4.0, calf: -2.0}\nstates:",
            "poses.reach: 4 rad is outside the limits",
        ),
    ] {
        let yaml = GRAPH.replacen(from, to, 1);
        assert_ne!(yaml, GRAPH, "pattern {from}");
        let error = ArbiterCore::new(RobotModel::tutu(), graph(&yaml), ArbiterConfig::default()).unwrap_err();
        assert!(error.to_string().contains(why), "{error}");
    }
    let crouch = GRAPH.replacen("states:", "poses:\n  crouch: {hip: 0.0, thigh: 1.0, calf: -2.0}\nstates:", 1);
    let crouch = crouch.replacen("pose: lying, duration_s", "pose: crouch, duration_s", 1);
    assert!(ArbiterCore::new(RobotModel::tutu(), graph(&crouch), ArbiterConfig::default()).is_ok());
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

/// The robot state went stale (the bridge or the sim paused): a move is refused, naming why, rather
/// than accepted and run on its clock alone to `done`; damping is still accepted; a state arriving
/// again makes the move acceptable again.
#[test]
fn a_move_is_refused_once_the_robot_state_has_gone_stale() {
    let mut a = arbiter();
    run(&mut a, 0, 500 * MS);
    a.on_command(command("stand", 1000 * MS));
    let out = a.step(1000 * MS);
    assert!(out.targets.is_none());
    let (skill, accepted, reason) = out.answer.unwrap();
    assert_eq!((skill.as_str(), accepted), ("stand", false), "{reason}");
    assert!(reason.contains("needs fresh robot state") && reason.contains("500 ms old"), "{reason}");
    assert_eq!(a.state(), "passive");
    // Three seconds on, still nothing: no `stand_up` clock ran out into `stand`.
    for k in 51..200 {
        a.step(k * 20 * MS);
    }
    assert_eq!(a.state(), "passive");
    a.on_command(command("damp", 4000 * MS));
    assert!(a.step(4000 * MS).answer.unwrap().1, "damping needs no robot state");
    run(&mut a, 4020 * MS, 4100 * MS);
    a.on_command(command("stand", 4120 * MS));
    run(&mut a, 4120 * MS, 4140 * MS);
    assert_eq!(a.state(), "stand_up", "{}", a.behavior_state(4140 * MS).reason);
}

// ---- Runner states, blending, safety gating and goals, on the shipped graph ----

use abot_msgs::abot_msgs::msg::JointTargets;
use abot_msgs::geometry_msgs::msg::TransformStamped;
use abot_msgs::geometry_msgs::msg::{PoseStamped, Twist};
use abot_msgs::nav_msgs::msg::Odometry;
use abot_msgs::tf2_msgs::msg::TFMessage;

const SHIPPED: &str = include_str!("../../../launch_configs/behavior_graph.yaml");

fn shipped() -> ArbiterCore {
    ArbiterCore::new(RobotModel::tutu(), graph(SHIPPED), ArbiterConfig::default()).unwrap()
}

/// Robot state standing in the nominal pose (URDF order), level, stamped `t`.
fn standing_state(t: Nanos) -> LowState {
    let model = RobotModel::tutu();
    let mut s = LowState::default();
    s.header.stamp = to_ros_time(t);
    for (j, q) in model.nominal_pose().iter().enumerate() {
        s.motor_state[j].q = *q;
    }
    s.imu_orientation.w = 1.0;
    // Standing still, the accelerometer reads gravity's reaction.
    s.imu_linear_acceleration.z = abot_robot::GRAVITY;
    s
}

/// Runner targets in the robot's motor order (FR, FL, RR, RL, unlike the URDF): matched by name,
/// not position. Every joint's q is nominal + `offset`, with gain `kp`.
fn runner_targets(input: Nanos, offset: f64, kp: f64) -> JointTargets {
    let model = RobotModel::tutu();
    let names: Vec<String> = model.motor_order().to_vec();
    let q0 = model.nominal_pose();
    let q = names.iter().map(|n| q0[model.joint_index(n).unwrap()] + offset).collect();
    let mut t = JointTargets {
        joint_names: names,
        q,
        dq: vec![0.0; 12],
        kp: vec![kp; 12],
        kd: vec![1.0; 12],
        tau_ff: vec![0.0; 12],
        ..Default::default()
    };
    t.input_stamp = to_ros_time(input);
    t
}

/// One tick at `t` with a fresh standing state and, if given, runner output computed from it.
fn tick(a: &mut ArbiterCore, t: Nanos, runner: Option<(f64, f64)>) -> Option<JointTargets> {
    a.on_lowstate(standing_state(t), t);
    if let Some((offset, kp)) = runner {
        a.on_runner_targets("locomotion", runner_targets(t, offset, kp), t).unwrap();
    }
    a.step(t).targets
}

/// The shipped graph, stood up and holding, at t = 3 s; the runner is alive throughout.
fn standing_arbiter() -> ArbiterCore {
    stood_up(shipped())
}

/// `a` stood up and holding at t = 3 s, the runner alive throughout.
fn stood_up(mut a: ArbiterCore) -> ArbiterCore {
    tick(&mut a, 0, Some((0.0, 40.0)));
    a.on_command(command("stand", 0));
    let mut t = 0;
    while t <= 3000 * MS {
        tick(&mut a, t, Some((0.0, 40.0)));
        t += 20 * MS;
    }
    assert_eq!(a.state(), "stand");
    a
}

#[test]
fn runner_targets_are_forwarded_by_joint_name_after_a_smooth_blend() {
    let model = RobotModel::tutu();
    let mut a = standing_arbiter();
    a.on_command(command("walk", 3020 * MS));
    let mut previous = tick(&mut a, 3000 * MS, Some((0.1, 30.0))).unwrap();
    let mut worst: f64 = 0.0;
    for k in 1..=40 {
        let t = (3000 + 20 * k) * MS;
        let out = tick(&mut a, t, Some((0.1, 30.0))).unwrap();
        worst = previous.q.iter().zip(&out.q).map(|(p, q)| (q - p).abs()).fold(worst, f64::max);
        previous = out;
    }
    assert_eq!(a.state(), "locomotion");
    assert_eq!(a.behavior_state(3800 * MS).active_runner, "locomotion");
    // After the 0.5 s blend the runner's targets come through, each on its own joint.
    let q0 = model.nominal_pose();
    for (j, q) in previous.q.iter().enumerate() {
        assert!((q - (q0[j] + 0.1)).abs() < 1e-9, "{}: {q}", model.joint_names()[j]);
    }
    assert_eq!(previous.kp, vec![30.0; 12]);
    assert_eq!(previous.joint_names, model.joint_names());
    // 0.1 rad over a 0.5 s min-jerk blend: at most 1.875 · 0.1 · 0.02 / 0.5 per tick.
    assert!(worst < 0.0076, "largest per-tick step {worst}");
}

#[test]
fn malformed_runner_targets_are_rejected_with_reasons() {
    let mut a = standing_arbiter();
    let t = 3000 * MS;
    type Spoil = fn(&mut JointTargets);
    let cases: [(&str, Spoil); 5] = [
        ("NaN", |j| j.q[3] = f64::NAN),
        ("unknown joint", |j| j.joint_names[0] = "FR_knee_joint".into()),
        ("11 values", |j| {
            j.kd.pop();
        }),
        ("gains outside", |j| j.kp[0] = 5000.0),
        ("gains outside", |j| j.kd[0] = -1.0),
    ];
    for (why, spoil) in cases {
        let mut bad = runner_targets(t, 0.0, 40.0);
        spoil(&mut bad);
        let error = a.on_runner_targets("locomotion", bad, t).unwrap_err();
        assert!(error.to_lowercase().contains(&why.to_lowercase()), "{why}: {error}");
    }
    assert_eq!(a.runner_feed("locomotion").unwrap().rejected, 5);
}

#[test]
fn walk_is_refused_without_a_live_runner_or_away_from_the_standing_pose() {
    let mut a = standing_arbiter();
    // The runner went quiet at 3 s.
    a.on_command(command("walk", 3200 * MS));
    for k in 0..=10 {
        tick(&mut a, (3000 + 20 * k) * MS, None);
    }
    let answer = a.behavior_state(3200 * MS);
    assert!(!answer.last_command_accepted && answer.reason.contains("no fresh output"), "{}", answer.reason);
    assert_eq!(a.state(), "stand");

    let mut a = standing_arbiter();
    let t = 3020 * MS;
    let mut bent = standing_state(t);
    bent.motor_state[2].q -= 0.4;
    a.on_lowstate(bent, t);
    a.on_runner_targets("locomotion", runner_targets(t, 0.0, 40.0), t).unwrap();
    a.on_command(command("walk", t));
    a.step(t);
    let answer = a.behavior_state(t);
    assert!(!answer.last_command_accepted && answer.reason.contains("rad of `nominal`"), "{}", answer.reason);
}

fn walking_arbiter() -> (ArbiterCore, Nanos) {
    let mut a = standing_arbiter();
    a.on_command(command("walk", 3020 * MS));
    let mut t = 3020 * MS;
    while t <= 4000 * MS {
        tick(&mut a, t, Some((0.0, 40.0)));
        t += 20 * MS;
    }
    assert_eq!(a.state(), "locomotion");
    (a, t)
}

#[test]
fn runner_frames_go_out_one_per_tick_in_order_when_one_comes_late_and_the_next_early() {
    let (mut a, mut t) = walking_arbiter();
    let q0 = RobotModel::tutu().nominal_pose();
    let mut forwarded = Vec::new();
    let mut out = |a: &mut ArbiterCore, t: Nanos| {
        let q = a.step(t).targets.expect("targets while walking").q;
        forwarded.push(((q[0] - q0[0]) * 100.0).round() as i64);
    };
    // Frame 1 before its tick; frame 2 misses tick 2 and comes just after it, frame 3 just before
    // tick 3; then one a tick again.
    a.on_lowstate(standing_state(t), t);
    a.on_runner_targets("locomotion", runner_targets(t, 0.01, 40.0), t).unwrap();
    out(&mut a, t);
    t += 20 * MS;
    a.on_lowstate(standing_state(t), t);
    out(&mut a, t);
    a.on_runner_targets("locomotion", runner_targets(t, 0.02, 40.0), t + MS).unwrap();
    for k in 3..=5 {
        t += 20 * MS;
        a.on_lowstate(standing_state(t), t);
        a.on_runner_targets("locomotion", runner_targets(t, 0.01 * k as f64, 40.0), t - MS).unwrap();
        out(&mut a, t);
    }
    // The late frame costs one repeat; none is skipped (forwarding the newest sent 1 1 3 4 5: a
    // double step, which in a fast swing drove a calf past its velocity limit).
    assert_eq!(forwarded, [1, 1, 2, 3, 4]);
}

#[test]
fn in_lockstep_the_frame_of_this_ticks_state_goes_out() {
    let (mut a, t) = walking_arbiter();
    a.forward_in_order(false);
    let t = t + 20 * MS;
    a.on_lowstate(standing_state(t), t);
    // The previous tick's frame came late; the shell then waited for this tick's.
    a.on_runner_targets("locomotion", runner_targets(t - 20 * MS, 0.01, 40.0), t).unwrap();
    a.on_runner_targets("locomotion", runner_targets(t, 0.02, 40.0), t).unwrap();
    let q = a.step(t).targets.unwrap().q;
    let q0 = RobotModel::tutu().nominal_pose();
    assert!((q[0] - q0[0] - 0.02).abs() < 1e-9, "{}", q[0] - q0[0]);
}

#[test]
fn a_stale_runner_under_an_upright_walking_robot_steps_it_to_a_stop_then_stands() {
    let quiet_from = walking_arbiter().1;
    let (mut a, mut t) = braking_arbiter();
    assert!(t < quiet_from + 200 * MS, "still forwarded a silent runner until {}", t - quiet_from);
    let reason = a.behavior_state(t).reason;
    assert!(reason.contains("stale") && reason.contains("upright"), "{reason}");
    // The arbiter's own trot: two legs swing (softer) while two stand, then all four stand.
    let model = RobotModel::tutu();
    let mut swinging_ticks = 0;
    while a.state() == "brake" {
        let out = tick(&mut a, t, None).unwrap();
        assert!(out.kp.iter().all(|k| *k > 0.0), "braking steps, it does not damp");
        let soft: Vec<&str> = model
            .legs()
            .iter()
            .filter(|l| out.kp[l.joints[0]] < out.kp.iter().cloned().fold(0.0, f64::max))
            .map(|l| l.name)
            .collect();
        if !soft.is_empty() {
            assert!(matches!(soft[..], ["FL", "RR"] | ["FR", "RL"]), "a diagonal pair swings, not {soft:?}");
            swinging_ticks += 1;
        }
        t += 20 * MS;
        assert!(t < quiet_from + 3500 * MS, "never stood: {}", a.behavior_state(t).reason);
    }
    assert!(swinging_ticks >= 5, "it stepped for {swinging_ticks} ticks");
    assert_eq!(a.state(), "stand");
    assert!(a.behavior_state(t).reason.contains("stepped to a stop"), "{}", a.behavior_state(t).reason);
    for _ in 0..100 {
        t += 20 * MS;
        tick(&mut a, t, None);
    }
    assert_eq!(a.state(), "stand");
}

/// A walking arbiter whose runner went quiet: braking at the returned time.
fn braking_arbiter() -> (ArbiterCore, Nanos) {
    let (mut a, mut t) = walking_arbiter();
    while a.state() == "locomotion" {
        tick(&mut a, t, None);
        t += 20 * MS;
    }
    assert_eq!(a.state(), "brake");
    (a, t)
}

#[test]
fn a_robot_tipping_sideways_while_braking_raises_the_low_sides_legs() {
    let (mut a, t) = braking_arbiter();
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.6, 0.0, 0.0);
    let mut s = standing_state(t);
    (s.imu_orientation.w, s.imu_orientation.x) = (q.w, q.i);
    a.on_lowstate(s, t);
    a.step(t);
    assert_eq!(a.state(), "fall", "{}", a.behavior_state(t).reason);
    assert!(a.behavior_state(t).reason.contains("tilt"), "{}", a.behavior_state(t).reason);
}

#[test]
fn a_brake_with_no_current_base_estimate_stands_at_once_and_says_why() {
    let (mut a, mut t) = walking_arbiter();
    // The robot's clock went back (a reset): its states arrive fresh, but the estimator refuses to
    // integrate what it has already passed, so the estimate is not the newest state's.
    let old = 3000 * MS;
    while a.state() == "locomotion" {
        a.on_lowstate(standing_state(old), t);
        a.step(t);
        t += 20 * MS;
    }
    assert_eq!(a.state(), "stand");
    let reason = a.behavior_state(t).reason;
    assert!(reason.contains("no trot") && reason.contains("base estimate"), "{reason}");
    assert!(a.step(t).targets.is_some_and(|out| out.kp.iter().all(|k| *k > 0.0)), "standing holds");
}

#[test]
fn a_brake_needs_its_time_limit_its_successor_and_a_tilt_guard() {
    let model = RobotModel::tutu();
    let graph = |brake: &str| {
        let yaml = format!(
            "initial: passive\nestop_state: passive\nestop_reset_skill: reset\nstates:\n  passive: {{behavior: damping}}\n  stand: {{behavior: hold, pose: nominal}}\n  brake: {brake}\nskills:\n  reset: {{to: passive, from: [passive]}}\n"
        );
        let spec: GraphSpec = serde_yaml::from_str(&yaml).unwrap();
        ArbiterCore::new(model.clone(), spec, ArbiterConfig::default()).map(|_| ()).map_err(|e| e.to_string())
    };
    let guard = "max_tilt_deg: 30.0, on_fault: passive";
    assert!(graph(&format!("{{behavior: brake, duration_s: 3.0, next: stand, {guard}}}")).is_ok());
    let no_next = graph(&format!("{{behavior: brake, duration_s: 3.0, {guard}}}")).unwrap_err();
    assert!(no_next.contains("`brake` needs `duration_s` and `next`"), "{no_next}");
    let no_limit = graph(&format!("{{behavior: brake, next: stand, {guard}}}")).unwrap_err();
    assert!(no_limit.contains("`brake` needs `duration_s` and `next`"), "{no_limit}");
    let unguarded = graph("{behavior: brake, duration_s: 3.0, next: stand}").unwrap_err();
    assert!(unguarded.contains("needs max_tilt_deg and on_fault"), "{unguarded}");
}

#[test]
fn a_stale_runner_with_the_robot_tilted_sends_it_to_recovery_then_to_rest() {
    let (mut a, mut t) = walking_arbiter();
    // 25 deg of roll: inside the tilt guard (30), beyond `upright_deg` (20).
    let q = nalgebra::UnitQuaternion::from_euler_angles(25f64.to_radians(), 0.0, 0.0);
    let leaning = |t| {
        let mut s = standing_state(t);
        (s.imu_orientation.w, s.imu_orientation.x) = (q.w, q.i);
        s
    };
    while a.state() == "locomotion" {
        a.on_lowstate(leaning(t), t);
        a.step(t);
        t += 20 * MS;
    }
    assert_eq!(a.state(), "recovery");
    assert!(a.behavior_state(t).reason.contains("stale"), "{}", a.behavior_state(t).reason);
    a.on_lowstate(leaning(t), t);
    let out = a.step(t).targets.unwrap();
    assert!(out.kp.iter().all(|k| *k == 0.0), "recovery damps first");
    for _ in 0..150 {
        t += 20 * MS;
        tick(&mut a, t, None);
    }
    assert_eq!(a.state(), "passive");
}

#[test]
fn a_runner_fed_from_an_old_robot_state_counts_as_stale() {
    let (mut a, mut t) = walking_arbiter();
    for _ in 0..10 {
        a.on_lowstate(standing_state(t), t);
        // Output keeps coming, but computed from a state frozen at the start.
        a.on_runner_targets("locomotion", runner_targets(4000 * MS, 0.0, 40.0), t).unwrap();
        a.step(t);
        t += 20 * MS;
    }
    assert_eq!(a.state(), "brake", "{}", a.behavior_state(t).reason);
    assert!(a.behavior_state(t).reason.contains("stale"));
}

#[test]
fn tipping_over_while_walking_raises_the_low_sides_legs_then_damps_and_a_nan_attitude_damps_at_once() {
    let model = RobotModel::tutu();
    let (mut a, mut t) = walking_arbiter();
    // 34 deg of roll about +x: the left side up, the robot tipping onto its right legs.
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.6, 0.0, 0.0);
    let tipped = |t| {
        let mut s = standing_state(t);
        (s.imu_orientation.w, s.imu_orientation.x) = (q.w, q.i);
        s
    };
    a.on_lowstate(tipped(t), t);
    a.on_runner_targets("locomotion", runner_targets(t, 0.0, 40.0), t).unwrap();
    let out = a.step(t).targets.unwrap();
    assert_eq!(a.state(), "fall");
    assert!(a.behavior_state(t).reason.contains("tilt"), "{}", a.behavior_state(t).reason);
    // The graph's `prop` on the right legs (by name), `nominal` on the left ones, not damping.
    let thigh = |leg: &str| out.q[model.joint_index(&format!("{leg}_thigh_joint")).unwrap()];
    for leg in ["FR", "RR"] {
        assert!((thigh(leg) - 3.0).abs() < 1e-9, "{leg} thigh {}", thigh(leg));
    }
    for leg in ["FL", "RL"] {
        assert!((thigh(leg) - 0.8).abs() < 1e-9, "{leg} thigh {}", thigh(leg));
    }
    assert!(out.kp.iter().all(|k| *k > 0.0));
    // The side is the one of the trip: rolling through level and beyond does not swap the legs.
    let over = nalgebra::UnitQuaternion::from_euler_angles(-0.3, 0.0, 0.0);
    let mut s = standing_state(t + 20 * MS);
    (s.imu_orientation.w, s.imu_orientation.x) = (over.w, over.i);
    a.on_lowstate(s, t + 20 * MS);
    let out = a.step(t + 20 * MS).targets.unwrap();
    assert!((out.q[model.joint_index("FR_thigh_joint").unwrap()] - 3.0).abs() < 1e-9);
    // Two seconds later: damping, then the fold.
    let mut out = None;
    for _ in 0..110 {
        t += 20 * MS;
        a.on_lowstate(tipped(t), t);
        out = a.step(t).targets;
    }
    assert_eq!(a.state(), "recovery");
    assert!(out.unwrap().kp.iter().all(|k| *k == 0.0), "recovery damps");
    // Tipping forward (a pure pitch) has no low side: damping at once, as before `on_tilt`.
    let (mut a, t) = walking_arbiter();
    let pitch = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.6, 0.0);
    let mut s = standing_state(t);
    (s.imu_orientation.w, s.imu_orientation.y) = (pitch.w, pitch.j);
    a.on_lowstate(s, t);
    a.on_runner_targets("locomotion", runner_targets(t, 0.0, 40.0), t).unwrap();
    a.step(t);
    assert_eq!(a.state(), "recovery");

    // A NaN attitude is refused outright: the state goes stale and the runner gate trips.
    let (mut a, mut t) = walking_arbiter();
    for _ in 0..10 {
        let mut broken = standing_state(t);
        broken.imu_orientation.w = f64::NAN;
        a.on_lowstate(broken, t);
        a.step(t);
        t += 20 * MS;
    }
    assert!(a.rejected_inputs >= 10);
    assert_eq!(a.state(), "recovery");
}

#[test]
fn stand_while_walking_steps_to_a_stop_then_stands_past_stand_up() {
    let (mut a, mut t) = walking_arbiter();
    a.on_command(command("stand", t));
    tick(&mut a, t, Some((0.0, 40.0)));
    assert_eq!(a.state(), "brake", "routed past stand_up, through the brake");
    assert_eq!(a.behavior_state(t).active_runner, "arbiter");
    let mut seen = vec![a.state().to_string()];
    for _ in 0..150 {
        t += 20 * MS;
        tick(&mut a, t, Some((0.0, 40.0)));
        if seen.last().map(String::as_str) != Some(a.state()) {
            seen.push(a.state().to_string());
        }
    }
    assert_eq!(seen, ["brake", "stand"]);
}

#[test]
fn estop_is_immediate_and_a_reset_queued_before_it_does_not_undo_it() {
    let (mut a, t) = walking_arbiter();
    a.on_command(command("estop_reset", t));
    a.on_estop(true);
    let out = tick(&mut a, t, Some((0.0, 40.0))).unwrap();
    assert_eq!(a.state(), "estop");
    assert!(a.behavior_state(t).estop_latched);
    assert!(out.kp.iter().all(|k| *k == 0.0) && out.kd.iter().all(|k| *k > 0.0), "damping, no blend");
}

fn odometry_at(x: f64) -> Odometry {
    let mut o = Odometry::default();
    o.pose.pose.position.x = x;
    o.pose.pose.orientation.w = 1.0;
    o
}

#[test]
fn a_goal_walks_from_standing_and_any_command_interrupts_it() {
    let mut a = standing_arbiter();
    let t = 3020 * MS;
    a.on_odometry(odometry_at(0.0));
    let mut goal = PoseStamped::default();
    goal.header.frame_id = "base".into();
    goal.pose.position.x = 2.0;
    a.on_goal(goal).unwrap();
    a.on_lowstate(standing_state(t), t);
    a.on_runner_targets("locomotion", runner_targets(t, 0.0, 40.0), t).unwrap();
    let out = a.step(t);
    assert_eq!(a.state(), "locomotion");
    let u = out.goal_velocity.expect("approach velocity");
    assert!(u.linear.x > 0.0 && u.linear.y.abs() < 1e-12 && u.angular.z.abs() < 1e-12, "{u:?}");
    assert!(a.goal().is_some());

    // Reached: one zero command, and the goal is done.
    a.on_odometry(odometry_at(1.97));
    let t = t + 20 * MS;
    a.on_lowstate(standing_state(t), t);
    a.on_runner_targets("locomotion", runner_targets(t, 0.0, 40.0), t).unwrap();
    let out = a.step(t);
    assert_eq!(out.goal_velocity.map(|u| u.linear.x), Some(0.0));
    assert_eq!(a.behavior_state(t).reason, "goal reached");

    // A new goal, then `stand`: the goal is dropped and the runner told to stop.
    a.on_odometry(odometry_at(0.0));
    let mut goal = PoseStamped::default();
    goal.header.frame_id = "odom".into();
    goal.pose.position.x = 3.0;
    a.on_goal(goal).unwrap();
    let t = t + 20 * MS;
    tick(&mut a, t, Some((0.0, 40.0)));
    assert!(a.goal().is_some());
    a.on_command(command("stand", t + 20 * MS));
    a.on_lowstate(standing_state(t + 20 * MS), t + 20 * MS);
    let out = a.step(t + 20 * MS);
    assert!(a.goal().is_none());
    assert_eq!(out.goal_velocity.map(|u| u.linear.x), Some(0.0));
    assert_eq!(a.state(), "brake", "a stand from a walk steps to a stop first");
}

fn transform(parent: &str, child: &str, at: Nanos, x: f64, y: f64, yaw: f64) -> TFMessage {
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    let mut t = TransformStamped::default();
    (t.header.frame_id, t.header.stamp, t.child_frame_id) = (parent.into(), to_ros_time(at), child.into());
    (t.transform.translation.x, t.transform.translation.y) = (x, y);
    let r = &mut t.transform.rotation;
    (r.w, r.x, r.y, r.z) = (q.w, q.i, q.j, q.k);
    TFMessage { transforms: vec![t] }
}

#[test]
fn a_goal_in_any_frame_tf_links_to_odom_is_placed_with_tf_and_others_are_refused() {
    let goal_in = |frame: &str, x: f64, y: f64, at: Nanos| {
        let mut goal = PoseStamped::default();
        (goal.header.frame_id, goal.header.stamp) = (frame.into(), to_ros_time(at));
        (goal.pose.position.x, goal.pose.position.y, goal.pose.orientation.w) = (x, y, 1.0);
        goal
    };
    let mut a = standing_arbiter();
    let t = 3020 * MS;
    a.on_odometry(odometry_at(0.0));
    // A nav stack's map, odom 5 m east of its origin and turned 90°: map (5, 2) is odom (2, 0).
    a.on_tf(&transform("map", "odom", t - 500 * MS, 5.0, 0.0, std::f64::consts::FRAC_PI_2), false).unwrap();
    a.on_goal(goal_in("map", 5.0, 2.0, 0)).unwrap();
    tick(&mut a, t, Some((0.0, 40.0)));
    assert_eq!(a.state(), "locomotion");
    let goal = a.goal().expect("placed");
    assert!((goal.x - 2.0).abs() < 1e-9 && goal.y.abs() < 1e-9, "{goal:?}");

    // A frame no transform knows, and one too old for the stamp: refused, saying why.
    a.on_goal(goal_in("elsewhere", 1.0, 0.0, 0)).unwrap();
    tick(&mut a, t + 20 * MS, Some((0.0, 40.0)));
    let state = a.behavior_state(t + 20 * MS);
    assert!(!state.last_command_accepted && state.reason.contains("`elsewhere`"), "{}", state.reason);
    a.on_goal(goal_in("map", 5.0, 2.0, t + 5000 * MS)).unwrap();
    tick(&mut a, t + 40 * MS, Some((0.0, 40.0)));
    let state = a.behavior_state(t + 40 * MS);
    assert!(!state.last_command_accepted && state.reason.contains("after the newest"), "{}", state.reason);

    // A malformed transform is refused and counted; the buffer keeps the good ones.
    let mut bad = transform("map", "odom", t, 0.0, 0.0, 0.0);
    bad.transforms[0].transform.rotation.w = 0.0;
    assert!(a.on_tf(&bad, false).unwrap_err().contains("unit quaternion"));
    assert_eq!(a.tf_rejected, 1);
    a.on_goal(goal_in("map", 5.0, 2.0, 0)).unwrap();
    tick(&mut a, t + 60 * MS, Some((0.0, 40.0)));
    assert!(a.behavior_state(t + 60 * MS).last_command_accepted);
}

#[test]
fn a_restarted_arbiter_starts_from_what_the_bridge_reports() {
    use abot_msgs::abot_msgs::msg::BridgeStatus;
    let report = |watchdog: u8, commands: u64, estop: bool| BridgeStatus {
        watchdog,
        commands_received: commands,
        estop_latched: estop,
        watchdog_reason: "test".into(),
        ..Default::default()
    };
    let started = |status: BridgeStatus, state: LowState| {
        let mut a = shipped();
        a.on_lowstate(state, 0);
        a.on_bridge_status(&status, 0);
        a.step(0);
        a
    };
    // A fresh boot: the bridge has never been commanded.
    let a = started(report(BridgeStatus::WATCHDOG_DAMPING, 0, false), standing_state(0));
    assert_eq!(a.state(), "passive");
    // Restarted over a robot the bridge still holds upright: stand, blended from the joints.
    let model = RobotModel::tutu();
    let mut crouched = standing_state(0);
    let knee = model.joint_index("FL_calf_joint").unwrap();
    crouched.motor_state[knee].q -= 0.2;
    let mut a = shipped();
    a.on_lowstate(crouched.clone(), 0);
    a.on_bridge_status(&report(BridgeStatus::WATCHDOG_HOLD, 900, false), 0);
    let first = a.step(0).targets.unwrap();
    assert_eq!(a.state(), "stand", "{}", a.behavior_state(0).reason);
    assert!(a.behavior_state(0).reason.contains("restarted"));
    assert!((first.q[knee] - crouched.motor_state[knee].q).abs() < 1e-3, "starts where the joint is, no jump");
    assert!(first.kp.iter().all(|k| *k > 0.0), "holds, does not damp");
    // The bridge damping: the rest of the recovery (damp, fold, passive).
    let a = started(report(BridgeStatus::WATCHDOG_DAMPING, 900, false), standing_state(0));
    assert_eq!(a.state(), "recovery");
    assert!(a.behavior_state(0).reason.contains("damping"), "{}", a.behavior_state(0).reason);
    // Holding, but the robot tipped: recovery too.
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.6, 0.0, 0.0);
    let mut tipped = standing_state(0);
    (tipped.imu_orientation.w, tipped.imu_orientation.x) = (q.w, q.i);
    assert_eq!(started(report(BridgeStatus::WATCHDOG_OK, 900, false), tipped).state(), "recovery");
    // An e-stop the bridge holds stays latched here.
    let a = started(report(BridgeStatus::WATCHDOG_DAMPING, 900, true), standing_state(0));
    assert_eq!(a.state(), "estop");
    // A stall: the bridge never let go → carry on; the bridge damped meanwhile → recovery.
    let (mut a, t) = walking_arbiter();
    assert!(!a.stalled(t) && a.stalled(t + 150 * MS) && !a.resumed());
    a.on_bridge_status(&report(BridgeStatus::WATCHDOG_HOLD, 900, false), t + 150 * MS);
    assert_eq!(a.state(), "locomotion");
    let (mut a, t) = walking_arbiter();
    a.stalled(t);
    assert!(a.stalled(t + 300 * MS));
    a.on_bridge_status(&report(BridgeStatus::WATCHDOG_DAMPING, 900, false), t + 300 * MS);
    assert_eq!(a.state(), "recovery");
    assert!(a.behavior_state(t + 300 * MS).reason.contains("stalled"));
    // A stall in the e-stop state: it stays there, latched (only `estop_reset` leaves it).
    let (mut a, t) = walking_arbiter();
    a.on_estop(true);
    tick(&mut a, t, Some((0.0, 40.0)));
    assert_eq!(a.state(), "estop");
    a.stalled(t);
    assert!(a.stalled(t + 300 * MS));
    a.on_bridge_status(&report(BridgeStatus::WATCHDOG_DAMPING, 900, true), t + 300 * MS);
    a.step(t + 300 * MS);
    assert_eq!(a.state(), "estop");
    // Only the first report counts.
    let mut a = started(report(BridgeStatus::WATCHDOG_DAMPING, 0, false), standing_state(0));
    a.on_bridge_status(&report(BridgeStatus::WATCHDOG_DAMPING, 900, true), 20 * MS);
    a.step(20 * MS);
    assert_eq!(a.state(), "passive");
}

#[test]
fn after_a_stall_only_a_report_of_what_the_bridge_does_now_counts() {
    use abot_msgs::abot_msgs::msg::BridgeStatus;
    let made = |watchdog: u8, at: i64| BridgeStatus {
        header: abot_msgs::std_msgs::msg::Header { stamp: to_ros_time(at), frame_id: String::new() },
        watchdog,
        commands_received: 900,
        ..Default::default()
    };
    let (mut a, t) = walking_arbiter();
    a.stalled(t);
    let noticed = t + 500 * MS;
    assert!(a.stalled(noticed));
    // Made before the stall: says nothing of it.
    assert!(!a.is_current(&made(BridgeStatus::WATCHDOG_OK, t - 10 * MS)));
    // Holding during the stall: the bridge may have damped since.
    assert!(!a.is_current(&made(BridgeStatus::WATCHDOG_HOLD, t + 60 * MS)));
    // Damping during the stall: it still is (no command has gone out since).
    assert!(a.is_current(&made(BridgeStatus::WATCHDOG_DAMPING, t + 210 * MS)));
    // Anything made once the stall was noticed.
    assert!(a.is_current(&made(BridgeStatus::WATCHDOG_HOLD, noticed)));
    // Taken: the arbiter resumes, and the next report is read as usual.
    a.on_bridge_status(&made(BridgeStatus::WATCHDOG_DAMPING, t + 210 * MS), noticed);
    assert_eq!(a.state(), "recovery");
    assert!(a.is_current(&made(BridgeStatus::WATCHDOG_OK, t - 10 * MS)));
}

#[test]
fn a_bridge_that_damped_for_want_of_commands_sends_the_arbiter_through_the_recovery() {
    use abot_msgs::abot_msgs::msg::BridgeStatus;
    // On sim time a stopped arbiter catches up tick by tick once continued: no gap shows in its
    // ticks, but the bridge damped meanwhile.
    let made = |watchdog: u8, at: i64, estop: bool, received: u64| BridgeStatus {
        header: abot_msgs::std_msgs::msg::Header { stamp: to_ros_time(at), frame_id: String::new() },
        watchdog,
        estop_latched: estop,
        commands_received: received,
        ..Default::default()
    };
    let (mut a, t) = walking_arbiter();
    a.stalled(t);
    // Before the arbiter has resumed from a first report, that report decides.
    assert!(!a.bridge_let_go(&made(BridgeStatus::WATCHDOG_DAMPING, t - 100 * MS, false, 0), t));
    a.on_bridge_status(&made(BridgeStatus::WATCHDOG_OK, t - 50 * MS, false, 0), t);
    assert!(a.resumed());
    let next = t + 20 * MS;
    // Holding, older than the newest report seen, an e-stop, a bridge never commanded: carry on.
    for (watchdog, at, estop, received) in [
        (BridgeStatus::WATCHDOG_OK, t, false, 900),
        (BridgeStatus::WATCHDOG_DAMPING, t - 10 * MS, false, 900),
        (BridgeStatus::WATCHDOG_DAMPING, t + 5 * MS, true, 900),
        (BridgeStatus::WATCHDOG_HOLD, t + 10 * MS, false, 900),
        (BridgeStatus::WATCHDOG_DAMPING, t + 15 * MS, false, 0),
        (BridgeStatus::WATCHDOG_OK, t + 16 * MS, false, 900),
    ] {
        assert!(!a.bridge_let_go(&made(watchdog, at, estop, received), next), "{watchdog} at {at}");
    }
    assert!(!a.stalled(next) && a.resumed());
    // The bridge began to damp: resume from that report, through the recovery.
    let report = made(BridgeStatus::WATCHDOG_DAMPING, next + 5 * MS, false, 900);
    let later = next + 20 * MS;
    assert!(a.bridge_let_go(&report, later) && !a.resumed());
    assert!(!a.stalled(later) && a.is_current(&report));
    a.on_bridge_status(&report, later);
    assert_eq!(a.state(), "recovery", "{}", a.behavior_state(later).reason);
    // The same damping reported again, or a new one while damping already: nothing more.
    for (watchdog, at) in [
        (BridgeStatus::WATCHDOG_DAMPING, later + 5 * MS),
        (BridgeStatus::WATCHDOG_OK, later + 10 * MS),
        (BridgeStatus::WATCHDOG_DAMPING, later + 15 * MS),
    ] {
        assert!(!a.bridge_let_go(&made(watchdog, at, false, 900), later + 20 * MS), "{watchdog} at {at}");
    }
}

#[test]
fn unsafe_graphs_are_refused() {
    for (from, to, why) in [
        ("estop:    {behavior: damping}", "estop:    {behavior: hold, pose: nominal}", "must be plain damping"),
        ("next: passive, feedforward: false}", "next: locomotion, feedforward: false}", "must not be a runner state"),
        ("on_fault: recovery", "on_fault: locomotion", "must not be a runner state"),
        ("    runner_stale_ms: 100.0\n", "", "needs runner_stale_ms"),
        ("    upright_deg: 20.0\n", "", "on_stale and upright_deg go together"),
        ("upright_deg: 20.0", "upright_deg: 40.0", "must not exceed max_tilt_deg"),
        ("on_stale: stand", "on_stale: locomotion", "must not be a runner state"),
        ("on_tilt: fall", "on_tilt: tracking", "must not be a runner state"),
        ("holding: stand,", "holding: locomotion,", "resume.holding `locomotion` must not be a runner state"),
        ("on_tilt: fall", "on_tilt: falling", "unknown state `falling`"),
        ("low: prop, high: nominal", "low: prop", "needs `low` and `high`"),
        ("low: prop, high: nominal", "low: prop, high: crouch", "unknown pose `crouch`"),
        ("high: nominal, duration_s: 2.0, next: recovery", "high: nominal, duration_s: 2.0", "together"),
        (
            "estop_reset: {to: passive, from: [estop]}",
            "estop_reset: {to: passive, from: [damp]}",
            "must be allowed from",
        ),
    ] {
        let yaml = SHIPPED.replacen(from, to, 1);
        assert_ne!(yaml, SHIPPED, "pattern {from}");
        let error = ArbiterCore::new(RobotModel::tutu(), graph(&yaml), ArbiterConfig::default()).unwrap_err();
        assert!(error.to_string().contains(why), "{why}: {error}");
    }
}

// ---- Nav2's contract: /cmd_vel alone drives the robot ----

fn twist(vx: f64, vy: f64, wz: f64) -> Twist {
    let mut t = Twist::default();
    (t.linear.x, t.linear.y, t.angular.z) = (vx, vy, wz);
    t
}

#[test]
fn huge_names_and_a_flood_of_future_commands_are_refused_before_the_queue() {
    let mut a = standing_arbiter();
    let huge = BehaviorCommand { skill: "x".repeat(1 << 20), ..Default::default() };
    assert!(a.check_command(&huge).unwrap_err().contains("at most 64"));
    let far = |k: i32| {
        let mut c = command("stand", 0);
        c.header.stamp.sec = 1_000_000 + k;
        c
    };
    for k in 0..32 {
        a.check_command(&far(k)).unwrap();
        a.on_command(far(k));
    }
    assert!(a.check_command(&far(99)).unwrap_err().contains("already wait"));
}

#[test]
fn a_fresh_cmd_vel_enters_locomotion_from_stand_and_only_from_stand() {
    // Lying and passive: a planner's /cmd_vel must not get the robot up.
    let mut a = shipped();
    tick(&mut a, 0, Some((0.0, 40.0)));
    a.on_cmd_vel(&twist(0.5, 0.0, 0.0)).unwrap();
    tick(&mut a, 20 * MS, Some((0.0, 40.0)));
    assert_eq!(a.state(), "passive");

    // Standing: a zero command is "stop", not "walk"; an absurd one (1e300, found by
    // tests/fuzz_inputs.rs) is garbage, refused by the envelope's bound, and starts nothing.
    let mut a = standing_arbiter();
    a.on_cmd_vel(&twist(0.0, 0.0, 0.0)).unwrap();
    let err = a.on_cmd_vel(&twist(1e300, 0.0, 0.0)).unwrap_err();
    assert!(err.contains("far beyond its limit"), "{err}");
    tick(&mut a, 3020 * MS, Some((0.0, 40.0)));
    assert_eq!(a.state(), "stand");
    // A non-zero one walks, as if `walk` had been sent; the answer says why.
    a.on_cmd_vel(&twist(0.0, 0.0, 0.3)).unwrap();
    let before = a.behavior_state(3040 * MS).commands_received;
    tick(&mut a, 3040 * MS, Some((0.0, 40.0)));
    assert_eq!(a.state(), "locomotion");
    let s = a.behavior_state(3040 * MS);
    assert!(s.reason.contains(topics::CMD_VEL.name), "{}", s.reason);
    assert_eq!(s.commands_received, before, "not an operator command");
    // Non-finite commands are refused by name.
    let err = a.on_cmd_vel(&twist(f64::NAN, 0.0, 0.0)).unwrap_err();
    assert!(err.contains("NaN"), "{err}");
}

#[test]
fn a_cmd_vel_does_not_walk_through_the_guards_or_the_estop() {
    // The runner went silent at 3 s: the entry guard refuses, reported once, and the robot stands.
    let mut a = standing_arbiter();
    for k in 0..10 {
        let t = (3200 + 20 * k) * MS;
        a.on_cmd_vel(&twist(0.5, 0.0, 0.0)).unwrap();
        a.on_lowstate(standing_state(t), t);
        let out = a.step(t);
        assert_eq!(a.state(), "stand");
        assert_eq!(out.changed, k == 0, "the refusal is reported once, not every tick");
    }
    let reason = a.behavior_state(3400 * MS).reason;
    assert!(reason.contains("`/cmd_vel` cannot apply `walk`") && reason.contains("no fresh output"), "{reason}");

    // E-stop latched: no walking on /cmd_vel.
    let mut a = standing_arbiter();
    a.on_estop(true);
    tick(&mut a, 3020 * MS, Some((0.0, 40.0)));
    a.on_cmd_vel(&twist(0.5, 0.0, 0.0)).unwrap();
    tick(&mut a, 3040 * MS, Some((0.0, 40.0)));
    assert_eq!(a.state(), "estop");
}

#[test]
fn without_cmd_vel_skill_the_graph_never_walks_unasked() {
    let mut spec = graph(SHIPPED);
    spec.cmd_vel_skill = None;
    let mut a = stood_up(ArbiterCore::new(RobotModel::tutu(), spec, ArbiterConfig::default()).unwrap());
    a.on_cmd_vel(&twist(0.5, 0.0, 0.0)).unwrap();
    tick(&mut a, 3020 * MS, Some((0.0, 40.0)));
    assert_eq!(a.state(), "stand");

    let mut bad = graph(SHIPPED);
    bad.cmd_vel_skill = Some("lie_down".into());
    let err = ArbiterCore::new(RobotModel::tutu(), bad, ArbiterConfig::default()).unwrap_err();
    assert!(err.to_string().contains("cmd_vel_skill `lie_down` must lead to a runner state"), "{err}");
}

#[test]
fn a_cmd_vel_takes_over_from_a_goal() {
    let mut a = standing_arbiter();
    a.on_odometry(odometry_at(0.0));
    let mut goal = PoseStamped::default();
    goal.header.frame_id = "base".into();
    goal.pose.position.x = 2.0;
    a.on_goal(goal).unwrap();
    tick(&mut a, 3020 * MS, Some((0.0, 40.0)));
    assert!(a.goal().is_some());
    a.on_cmd_vel(&twist(0.2, 0.0, 0.0)).unwrap();
    let out = a.step(3040 * MS);
    assert!(a.goal().is_none());
    assert_eq!(out.goal_velocity.map(|u| u.linear.x), Some(0.0), "the approach stops at once");
}

#[test]
fn lie_down_while_walking_steps_to_a_stop_and_settles_on_four_feet_first() {
    let (mut a, mut t) = walking_arbiter();
    a.on_command(command("lie_down", t));
    tick(&mut a, t, Some((0.0, 40.0)));
    assert_eq!(a.state(), "brake_to_settle");
    let mut seen = vec![a.state().to_string()];
    for _ in 0..200 {
        t += 20 * MS;
        tick(&mut a, t, Some((0.0, 40.0)));
        if seen.last().map(String::as_str) != Some(a.state()) {
            seen.push(a.state().to_string());
        }
    }
    assert_eq!(seen, ["brake_to_settle", "settle", "lie_down", "passive"]);
}

#[test]
fn a_goal_whose_orientation_is_not_a_rotation_is_refused() {
    let mut a = standing_arbiter();
    a.on_odometry(odometry_at(0.0));
    for (w, name) in [(0.0, "zero"), (f64::NAN, "NaN"), (5.0, "norm 5")] {
        let mut goal = PoseStamped::default();
        goal.header.frame_id = "odom".into();
        goal.pose.position.x = 1.0;
        goal.pose.orientation.w = w;
        let err = a.on_goal(goal).unwrap_err();
        assert!(err.contains("is not a rotation"), "{name}: {err}");
        let s = a.behavior_state(3000 * MS);
        assert!(!s.last_command_accepted && s.last_command == "goal_pose", "{name}: answered");
    }
    tick(&mut a, 3020 * MS, Some((0.0, 40.0)));
    assert_eq!(a.state(), "stand");
    assert!(a.goal().is_none());
}
