//! The bridge core against scripted inputs: name mapping, clamps, watchdogs, e-stop, bad input.

use abot_msgs::abot_msgs::msg::{JointTargets, LowCmd, LowState};
use abot_robot::RobotModel;
use motor_bridge::{posture_command, BridgeConfig, BridgeCore, Watchdog};

const TICK: i64 = 5_000_000;
const MS: i64 = 1_000_000;

/// The robot's motor order (its profile: FR, FL, RR, RL, unlike the URDF's FL, FR, RL, RR).
fn robot_order() -> Vec<String> {
    RobotModel::tutu().motor_order().to_vec()
}

fn bridge() -> (RobotModel, BridgeCore) {
    let model = RobotModel::tutu();
    let core = BridgeCore::new(&model, BridgeConfig::for_robot(&model)).unwrap();
    (model, core)
}

/// A robot state at the nominal pose, in the robot's order.
fn state(model: &RobotModel, seq: u32) -> LowState {
    let nominal = model.nominal_pose();
    let mut s = LowState { seq, ..Default::default() };
    for (slot, name) in robot_order().iter().enumerate() {
        s.motor_state[slot].q = nominal[model.joint_index(name).unwrap()];
    }
    s
}

fn command(model: &RobotModel, q: &[f64], kp: f64) -> JointTargets {
    posture_command(model.joint_names(), q, kp, 1.0, "test")
}

fn slot(name: &str) -> usize {
    robot_order().iter().position(|n| n == name).unwrap()
}

#[test]
fn commands_are_mapped_by_name_into_the_robots_order() {
    let (model, mut core) = bridge();
    let mut q = model.nominal_pose();
    // 0.1 rad from the measured pose: within one tick of the rate limit, so it goes out as given.
    q[model.joint_index("RL_thigh_joint").unwrap()] = 0.9;
    // Give the command in reversed name order: only names may matter.
    let mut c = command(&model, &q, 30.0);
    c.joint_names.reverse();
    c.q.reverse();
    core.on_command(&c, 0).unwrap();
    let out = core.tick(TICK, Some(&state(&model, 7)));
    assert_eq!(out.watchdog, Watchdog::Ok);
    assert_eq!(out.lowcmd.mode, LowCmd::MODE_SERVO);
    assert_eq!(out.lowcmd.seq, 7, "answers the state it was computed with");
    assert_eq!(out.lowcmd.motor_cmd[slot("RL_thigh_joint")].q, 0.9);
    assert_eq!(out.lowcmd.motor_cmd[slot("FR_calf_joint")].q, -1.5);
    // And the relayed state is in URDF order.
    let relay = out.lowstate_urdf.unwrap();
    assert_eq!(relay.motor_state[model.joint_index("FR_calf_joint").unwrap()].q, -1.5);
    assert_eq!(core.counters().position_clamps + core.counters().torque_clamps, 0);
}

#[test]
fn targets_beyond_limits_are_clamped_inside_the_margin() {
    let (model, mut core) = bridge();
    let mut q = model.nominal_pose();
    let calf = model.joint_index("FL_calf_joint").unwrap();
    q[calf] = -3.5; // below the calf limit
    core.on_command(&command(&model, &q, 5.0), 0).unwrap();
    let s = state(&model, 1);
    // Two radians away: the target gets there at the rate limit, and never past the margin.
    let mut sent = Vec::new();
    for k in 1..=30 {
        sent.push(core.tick(k * TICK, Some(&s)).lowcmd.motor_cmd[slot("FL_calf_joint")].q);
    }
    let inside = model.limits(calf).lower + 0.02;
    assert!(sent.iter().all(|&q| q >= inside - 1e-12), "{sent:?}");
    assert!((sent.last().unwrap() - inside).abs() < 1e-12, "{sent:?}");
    assert_eq!(core.counters().position_clamps, 30);
}

#[test]
fn a_target_step_becomes_a_ramp_at_a_fraction_of_the_joints_velocity_limit() {
    let (model, mut core) = bridge();
    let calf = model.joint_index("RL_calf_joint").unwrap();
    let start = model.nominal_pose();
    let factor = BridgeConfig::for_robot(&model).target_rate_factor;
    let per_tick = factor * model.limits(calf).velocity * 0.005; // 63 mrad at 0.8
    let s = state(&model, 1);
    core.on_command(&command(&model, &start, 30.0), 0).unwrap();
    for k in 1..=4 {
        core.tick(k * TICK, Some(&s));
    }
    assert_eq!(core.counters().rate_clamps, 0, "a target at the measured pose is sent as it is");
    // A runner's 50 Hz step of 0.3 rad (bending the knee further; the calf's range is below -0.84).
    let mut q = start.clone();
    q[calf] -= 0.3;
    core.on_command(&command(&model, &q, 30.0), 20 * MS).unwrap();
    let sent: Vec<f64> =
        (5..12).map(|k| core.tick(k * TICK, Some(&s)).lowcmd.motor_cmd[slot("RL_calf_joint")].q).collect();
    assert!((start[calf] - sent[0] - per_tick).abs() < 1e-9, "{sent:?}");
    for w in sent.windows(2) {
        assert!(w[0] - w[1] <= per_tick + 1e-9 && w[1] <= w[0], "{sent:?}");
    }
    let ticks = (0.3 / per_tick).ceil() as usize;
    assert!((sent[ticks - 1] - q[calf]).abs() < 1e-12, "there after {ticks} ticks: {sent:?}");
    assert_eq!(core.counters().rate_clamps, ticks as u64 - 1);
    // A late tick moves the target no further than an on-time one.
    q[calf] += 0.3;
    core.on_command(&command(&model, &q, 30.0), 60 * MS).unwrap();
    let late = core.tick(75 * MS, Some(&s)).lowcmd.motor_cmd[slot("RL_calf_joint")].q;
    assert!((late - (sent[6] + per_tick)).abs() < 1e-9, "{late}");
    // Other joints, whose targets did not move, went out as sent.
    let out = core.tick(80 * MS, Some(&s));
    assert_eq!(out.lowcmd.motor_cmd[slot("FR_calf_joint")].q, -1.5);
}

#[test]
fn a_velocity_target_beyond_the_rate_is_cut_and_damping_restarts_the_ramp_from_the_measured_pose() {
    let (model, mut core) = bridge();
    let thigh = model.joint_index("FL_thigh_joint").unwrap();
    let mut c = command(&model, &model.nominal_pose(), 30.0);
    c.dq[thigh] = 100.0;
    core.on_command(&c, 0).unwrap();
    let mut s = state(&model, 1);
    let out = core.tick(TICK, Some(&s));
    let rate = BridgeConfig::for_robot(&model).target_rate_factor * model.limits(thigh).velocity;
    assert!((out.lowcmd.motor_cmd[slot("FL_thigh_joint")].dq - rate).abs() < 1e-12);
    assert_eq!(core.counters().rate_clamps, 1);
    // E-stop, reset, and a command 1 rad away from where the leg now is: the target starts at
    // the measured position, not at the last target sent before the damping.
    core.on_estop(true);
    assert_eq!(core.tick(2 * TICK, Some(&s)).watchdog, Watchdog::Damping);
    core.on_estop_reset();
    s.motor_state[slot("FL_thigh_joint")].q = 0.3;
    let mut q = model.nominal_pose();
    q[thigh] = 1.3;
    core.on_command(&command(&model, &q, 30.0), 3 * TICK).unwrap();
    let out = core.tick(3 * TICK, Some(&s));
    let sent = out.lowcmd.motor_cmd[slot("FL_thigh_joint")].q;
    assert!((sent - (0.3 + rate * 0.005)).abs() < 1e-9, "{sent}");
}

#[test]
fn pd_torque_estimate_is_kept_inside_the_effort_limit() {
    let (model, mut core) = bridge();
    let mut q = model.nominal_pose();
    let thigh = model.joint_index("FR_thigh_joint").unwrap();
    q[thigh] += 1.0; // 1 rad error at kp 100 = 100 Nm > 23.7 Nm
    core.on_command(&command(&model, &q, 100.0), 0).unwrap();
    // The target ramps away from the measured pose; within a few ticks the torque would pass it.
    let out = (1..=5).map(|k| core.tick(k * TICK, Some(&state(&model, 1)))).last().unwrap();
    let m = &out.lowcmd.motor_cmd[slot("FR_thigh_joint")];
    let torque = m.kp * (m.q - 0.8) + m.tau_ff;
    assert!((torque - 23.7).abs() < 1e-9, "torque {torque}");
    assert!(core.counters().torque_clamps >= 1);
}

#[test]
fn stale_commands_hold_then_damp() {
    let (model, mut core) = bridge();
    core.on_command(&command(&model, &model.nominal_pose(), 30.0), 0).unwrap();
    let s = state(&model, 1);
    assert_eq!(core.tick(40_000_000, Some(&s)).watchdog, Watchdog::Ok);
    let hold = core.tick(60_000_000, Some(&s));
    assert_eq!(hold.watchdog, Watchdog::Hold);
    assert_eq!(hold.lowcmd.motor_cmd[0].kp, 30.0, "holding keeps the last targets");
    let damp = core.tick(205_000_000, Some(&s));
    assert_eq!(damp.watchdog, Watchdog::Damping);
    assert!(damp.lowcmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.kd == 2.0));
    // A fresh command brings it back.
    core.on_command(&command(&model, &model.nominal_pose(), 30.0), 210_000_000).unwrap();
    assert_eq!(core.tick(215_000_000, Some(&s)).watchdog, Watchdog::Ok);
}

#[test]
fn missing_robot_state_goes_passive_only_after_the_debounce() {
    let (model, mut core) = bridge();
    core.on_command(&command(&model, &model.nominal_pose(), 30.0), 0).unwrap();
    let s = state(&model, 1);
    core.tick(TICK, Some(&s));
    // One or a few misses: still servoing (debounced).
    for k in 2..11 {
        core.on_command(&command(&model, &model.nominal_pose(), 30.0), k * TICK).unwrap();
        assert_eq!(core.tick(k * TICK + 1, None).watchdog, Watchdog::Ok, "tick {k}");
    }
    let out = core.tick(11 * TICK, None);
    assert_eq!(out.watchdog, Watchdog::Passive);
    assert_eq!(out.lowcmd.mode, LowCmd::MODE_PASSIVE);
    assert_eq!(core.counters().lowstate_misses, 10);
    // State back: stays passive until a new command arrives after it.
    assert_eq!(core.tick(12 * TICK, Some(&s)).watchdog, Watchdog::Passive);
    core.on_command(&command(&model, &model.nominal_pose(), 30.0), 12 * TICK).unwrap();
    assert_eq!(core.tick(13 * TICK, Some(&s)).watchdog, Watchdog::Ok);
}

#[test]
fn estop_damps_on_the_next_tick_and_stays_latched_until_reset() {
    let (model, mut core) = bridge();
    let s = state(&model, 1);
    let c = command(&model, &model.nominal_pose(), 30.0);
    core.on_command(&c, 0).unwrap();
    core.on_estop(true);
    assert_eq!(core.tick(TICK, Some(&s)).watchdog, Watchdog::Damping);
    core.on_estop(false);
    core.on_command(&c, TICK).unwrap();
    assert_eq!(core.tick(2 * TICK, Some(&s)).watchdog, Watchdog::Damping, "false does not release");
    core.on_estop_reset();
    core.on_command(&c, 2 * TICK).unwrap();
    assert_eq!(core.tick(3 * TICK, Some(&s)).watchdog, Watchdog::Ok);
}

#[test]
fn bad_commands_are_rejected_and_counted_the_last_good_one_holds_and_only_a_stream_of_them_damps() {
    let (model, mut core) = bridge();
    let s = state(&model, 1);
    let good = command(&model, &model.nominal_pose(), 30.0);
    let mut nan = good.clone();
    nan.q[3] = f64::NAN;
    let mut unknown = good.clone();
    unknown.joint_names[0] = "FL_knee_joint".into();
    let mut ragged = good.clone();
    ragged.kd.pop();
    let mut missing = good.clone();
    for field in [&mut missing.q, &mut missing.dq, &mut missing.kp, &mut missing.kd, &mut missing.tau_ff] {
        field.pop();
    }
    missing.joint_names.pop();
    let mut wild_gain = good.clone();
    wild_gain.kp[0] = 1e6;
    let mut infinite_ff = good.clone();
    infinite_ff.tau_ff[5] = f64::INFINITY;
    for (bad, why) in [
        (nan, "non-finite"),
        (unknown, "unknown joint"),
        (ragged, "kd has 11 values"),
        (missing, "missing"),
        (wild_gain, "gains"),
        (infinite_ff, "non-finite"),
    ] {
        core.on_command(&good, 0).unwrap();
        let reason = core.on_command(&bad, 0).unwrap_err();
        assert!(reason.contains(why), "{reason}");
        // One bad command changes nothing: the good one before it still drives the motors.
        let out = core.tick(TICK, Some(&s));
        assert_eq!(out.watchdog, Watchdog::Ok, "{why}");
        assert!(out.lowcmd.motor_cmd.iter().all(|m| m.kp == 30.0 && m.q.is_finite() && m.tau_ff.is_finite()));
        // Nothing but bad commands for the damping time: damping, never a bad value.
        let mut t = TICK;
        while t < 250 * MS {
            core.on_command(&bad, t).unwrap_err();
            let out = core.tick(t, Some(&s));
            assert!(out.lowcmd.motor_cmd.iter().all(|m| m.q.is_finite() && m.tau_ff.is_finite() && m.kp <= 30.0));
            t += TICK;
        }
        let out = core.tick(t, Some(&s));
        assert_eq!(out.watchdog, Watchdog::Damping, "{why}");
        assert!(out.lowcmd.motor_cmd.iter().all(|m| m.kp == 0.0 && m.q.is_finite() && m.tau_ff == 0.0));
    }
    assert!(core.counters().commands_rejected >= 6 * 49);
    // Before any good command, a bad one leaves the robot damping.
    let (model, mut core) = bridge();
    let mut nan = command(&model, &model.nominal_pose(), 30.0);
    nan.q[0] = f64::NAN;
    core.on_command(&nan, 0).unwrap_err();
    assert_eq!(core.tick(TICK, Some(&state(&model, 1))).watchdog, Watchdog::Damping);
}

#[test]
fn a_joint_over_its_velocity_limit_loses_stiffness() {
    let (model, mut core) = bridge();
    core.on_command(&command(&model, &model.nominal_pose(), 30.0), 0).unwrap();
    let mut s = state(&model, 1);
    s.motor_state[slot("RR_calf_joint")].dq = 20.0; // limit 15.7 rad/s
    let out = core.tick(TICK, Some(&s));
    assert_eq!(out.lowcmd.motor_cmd[slot("RR_calf_joint")].kp, 0.0);
    assert_eq!(out.lowcmd.motor_cmd[slot("RR_thigh_joint")].kp, 30.0);
    assert_eq!(core.counters().velocity_guard_trips, 1);
}

#[test]
fn without_robot_state_the_motors_stay_passive() {
    let (model, mut core) = bridge();
    core.on_command(&command(&model, &model.nominal_pose(), 30.0), 0).unwrap();
    let out = core.tick(TICK, None);
    assert_eq!((out.watchdog, out.lowcmd.mode), (Watchdog::Passive, LowCmd::MODE_PASSIVE));
}

#[test]
fn a_joint_order_that_is_not_the_robots_is_refused() {
    let model = RobotModel::tutu();
    let mut order = robot_order();
    order[3] = order[0].clone();
    let config = |robot_joint_order| BridgeConfig { robot_joint_order, ..BridgeConfig::for_robot(&model) };
    assert!(BridgeCore::new(&model, config(order)).is_err());
    let mut order = robot_order();
    order[0] = "FR_knee_joint".into();
    assert!(BridgeCore::new(&model, config(order)).unwrap_err().to_string().contains("FR_knee_joint"));
}
