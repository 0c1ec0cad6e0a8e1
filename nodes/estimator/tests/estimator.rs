//! The estimator on synthetic motion with exactly known truth: a base translating and turning above
//! feet planted on the ground, its joint angles from the robot's own leg IK.

use abot_estimator::{BaseEstimator, EstimatorConfig};
use abot_msgs::abot_msgs::msg::LowState;
use abot_robot::RobotModel;
use nalgebra::{UnitQuaternion, Vector3};

const DT: f64 = 0.005;
/// The robot's foot order in LowState (its profile: Unitree FR, FL, RR, RL), not the model's leg order.
fn foot_names() -> [String; 4] {
    RobotModel::tutu().profile().foot_order.clone().try_into().expect("four feet")
}

/// Base pose at time t: moving at `v` (world) and turning at `yaw_rate` about world z.
struct Motion {
    start: Vector3<f64>,
    v: Vector3<f64>,
    yaw_rate: f64,
}

impl Motion {
    fn pose(&self, t: f64) -> (Vector3<f64>, UnitQuaternion<f64>) {
        (self.start + self.v * t, UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rate * t))
    }
}

/// Joint angles that keep the feet where they were planted at t = 0.
fn joints_at(model: &RobotModel, motion: &Motion, planted: &[Vector3<f64>], t: f64) -> Vec<f64> {
    let (p, r) = motion.pose(t);
    let mut q = model.nominal_pose();
    for (leg_index, leg) in model.legs().iter().enumerate() {
        let foot_base = r.inverse() * (planted[leg_index] - p);
        let angles = model.leg_ik(leg_index, &foot_base).expect("reachable");
        for (k, &j) in leg.joints.iter().enumerate() {
            q[j] = angles[k];
        }
    }
    q
}

fn state_at(
    model: &RobotModel,
    motion: &Motion,
    planted: &[Vector3<f64>],
    t: f64,
    accel_bias: Vector3<f64>,
) -> LowState {
    let q = joints_at(model, motion, planted, t);
    let (q_plus, q_minus) = (joints_at(model, motion, planted, t + 1e-5), joints_at(model, motion, planted, t - 1e-5));
    let (_, r) = motion.pose(t);
    let mut s = LowState::default();
    for j in 0..12 {
        s.motor_state[j].q = q[j];
        s.motor_state[j].dq = (q_plus[j] - q_minus[j]) / 2e-5;
    }
    let quat = r.quaternion();
    s.imu_orientation.w = quat.w;
    s.imu_orientation.x = quat.i;
    s.imu_orientation.y = quat.j;
    s.imu_orientation.z = quat.k;
    s.imu_angular_velocity.z = motion.yaw_rate;
    // Constant velocity: the accelerometer feels only the support against gravity.
    let specific_force = r.inverse() * Vector3::new(0.0, 0.0, abot_robot::GRAVITY) + accel_bias;
    s.imu_linear_acceleration.x = specific_force.x;
    s.imu_linear_acceleration.y = specific_force.y;
    s.imu_linear_acceleration.z = specific_force.z;
    s.foot_names = foot_names();
    s.foot_force = [40.0; 4];
    s
}

fn planted_feet(model: &RobotModel, motion: &Motion) -> Vec<Vector3<f64>> {
    let (p, r) = motion.pose(0.0);
    let q = model.nominal_pose();
    (0..4).map(|leg| p + r * model.foot_position(&q, leg).unwrap()).collect()
}

/// Tutu with point feet: the synthetic truth keeps foot centres planted, which a rolling sphere
/// foot would not (the estimator's rolling correction is graded in the sim, tests/locomotion.rs).
fn point_foot_tutu() -> RobotModel {
    let urdf = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/tutu.urdf")).unwrap();
    let urdf = urdf.replace(r#"<sphere radius="0.022"/>"#, r#"<box size="0.01 0.01 0.01"/>"#);
    let model = RobotModel::from_urdf_str(&urdf, RobotModel::tutu().profile().clone()).unwrap();
    assert!(model.legs().iter().all(|l| l.foot_radius == 0.0));
    model
}

fn run(motion: &Motion, accel_bias: Vector3<f64>, seconds: f64) -> (BaseEstimator, abot_estimator::BaseEstimate) {
    let model = point_foot_tutu();
    let planted = planted_feet(&model, motion);
    let mut estimator = BaseEstimator::new(model.clone(), EstimatorConfig::default());
    estimator.reset(motion.start);
    let mut last = None;
    let steps = (seconds / DT) as usize;
    for k in 1..=steps {
        last = Some(estimator.update(&state_at(&model, motion, &planted, k as f64 * DT, accel_bias), DT));
    }
    (estimator, last.unwrap())
}

#[test]
fn velocity_of_a_translating_and_turning_base_is_recovered() {
    let motion = Motion { start: Vector3::new(0.0, 0.0, 0.31), v: Vector3::new(0.3, -0.1, 0.0), yaw_rate: 0.4 };
    let (_, estimate) = run(&motion, Vector3::zeros(), 0.4);
    let error = (estimate.linear_velocity_world - motion.v).norm();
    println!("velocity error {error:.2e} m/s after 0.4 s");
    assert!(error < 1e-3, "{:?} vs {:?}", estimate.linear_velocity_world, motion.v);
    let (_, r) = motion.pose(0.4);
    assert!((estimate.linear_velocity_body - r.inverse() * motion.v).norm() < 1e-3);
    assert!((estimate.position - motion.pose(0.4).0).norm() < 0.01, "{:?}", estimate.position);
    assert_eq!(estimate.contacts, [true; 4]);
}

#[test]
fn stance_legs_hold_the_estimate_against_an_accelerometer_bias() {
    let motion = Motion { start: Vector3::new(0.0, 0.0, 0.31), v: Vector3::new(0.2, 0.0, 0.0), yaw_rate: 0.0 };
    let (_, estimate) = run(&motion, Vector3::new(0.5, 0.0, 0.0), 0.4);
    let error = (estimate.linear_velocity_world - motion.v).norm();
    println!("velocity error with a 0.5 m/s^2 accelerometer bias: {error:.4} m/s");
    assert!(error < 0.01, "{error}");
}

#[test]
fn contacts_are_matched_to_legs_by_foot_name() {
    let model = RobotModel::tutu();
    let estimator = BaseEstimator::new(model, EstimatorConfig::default());
    let mut s = LowState { foot_names: foot_names(), foot_force: [40.0; 4], ..Default::default() };
    s.foot_force[0] = 3.0; // FR in the robot's order is the model's second leg
    assert_eq!(estimator.contacts(&s), [true, false, true, true]);
    s.foot_names[0] = "tail".into(); // an unknown foot counts for nothing
    assert_eq!(estimator.contacts(&s), [true, false, true, true]);
}

#[test]
fn without_stance_the_filter_integrates_the_accelerometer() {
    let model = RobotModel::tutu();
    let mut estimator = BaseEstimator::new(model.clone(), EstimatorConfig::default());
    let mut s = LowState { foot_names: foot_names(), ..Default::default() };
    for (j, q) in model.nominal_pose().iter().enumerate() {
        s.motor_state[j].q = *q;
    }
    // Free fall: the accelerometer reads zero, every foot is off the ground.
    for _ in 0..100 {
        estimator.update(&s, DT);
    }
    let estimate = estimator.update(&s, DT);
    assert!((estimate.linear_velocity_world.z + abot_robot::GRAVITY * 101.0 * DT).abs() < 1e-9);
    assert_eq!(estimate.contacts, [false; 4]);
}
