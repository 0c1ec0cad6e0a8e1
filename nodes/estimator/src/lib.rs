//! Base-state estimation for legged locomotion from the robot's own sensors only (`/motor_bridge/lowstate`;
//! never simulator ground truth): orientation and body rates from the IMU, contacts from the foot
//! forces, and the base's linear velocity from a Kalman filter that predicts with the
//! accelerometer and corrects with the stance legs' kinematics (a foot on the ground does not move,
//! so the base moves opposite to it: v = −R (ω × p_foot + J q̇)).
//!
//! Pure: `update(state, dt)` in, estimate out.

use abot_msgs::abot_msgs::msg::LowState;
use abot_msgs::time::{from_ros_time, Nanos};
use abot_robot::RobotModel;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Filter settings.
#[derive(Debug, Clone)]
pub struct EstimatorConfig {
    /// A foot pressing harder than this is in stance, N.
    pub contact_force: f64,
    /// Accelerometer noise density driving the prediction, (m/s²)²·s.
    pub accel_noise: f64,
    /// Variance of one stance leg's velocity measurement, (m/s)².
    pub leg_velocity_noise: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig { contact_force: 20.0, accel_noise: 0.5, leg_velocity_noise: 0.01 }
    }
}

/// One estimate of the base state.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseEstimate {
    /// world ← base, from the IMU.
    pub orientation: UnitQuaternion<f64>,
    /// rad/s in the base frame, from the gyroscope.
    pub angular_velocity: Vector3<f64>,
    /// m/s in the world frame.
    pub linear_velocity_world: Vector3<f64>,
    /// m/s in the base frame.
    pub linear_velocity_body: Vector3<f64>,
    /// Dead-reckoned position in the world frame, m (drifts: for odometry, not for control).
    pub position: Vector3<f64>,
    /// Stance per leg, in the model's leg order (FL, FR, RL, RR).
    pub contacts: [bool; 4],
}

/// The estimator; feed it `/motor_bridge/lowstate` (joints in URDF order) every motor tick.
#[derive(Debug, Clone)]
pub struct BaseEstimator {
    model: RobotModel,
    config: EstimatorConfig,
    /// For each leg of the model, its foot link's name (matched against `LowState.foot_names`).
    foot_names: Vec<String>,
    velocity: Vector3<f64>,
    covariance: Matrix3<f64>,
    position: Vector3<f64>,
    /// The stamp of the last state fed (`feed`).
    last_stamp: Option<Nanos>,
}

/// What `feed` made of a robot state.
#[derive(Debug, Clone, PartialEq)]
pub enum Fed {
    Estimate(BaseEstimate),
    /// A non-finite value or an attitude that is no rotation: refused (one NaN would poison the
    /// filter for good).
    Refused,
    /// Stamped at or before the last one fed (a duplicate, or reordered): not integrated twice.
    Old,
}

const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -abot_robot::GRAVITY);

impl BaseEstimator {
    pub fn new(model: RobotModel, config: EstimatorConfig) -> Self {
        let foot_names = model.legs().iter().map(|l| format!("{}_foot", l.name)).collect();
        BaseEstimator {
            model,
            config,
            foot_names,
            velocity: Vector3::zeros(),
            covariance: Matrix3::identity(),
            position: Vector3::zeros(),
            last_stamp: None,
        }
    }

    /// One filter step with a robot state as it arrives: checked, and timed by its stamp (the
    /// step after the previous state, at most 50 ms).
    pub fn feed(&mut self, state: &LowState) -> Fed {
        let o = &state.imu_orientation;
        let (w, a) = (&state.imu_angular_velocity, &state.imu_linear_acceleration);
        let finite = state.motor_state.iter().all(|m| m.q.is_finite() && m.dq.is_finite())
            && [o.w, o.x, o.y, o.z, w.x, w.y, w.z, a.x, a.y, a.z].iter().all(|v| v.is_finite())
            && (o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z) > 0.5
            && state.foot_force.iter().all(|f| f.is_finite());
        if !finite {
            return Fed::Refused;
        }
        let stamp = from_ros_time(&state.header.stamp);
        if self.last_stamp.is_some_and(|last| stamp <= last) {
            return Fed::Old;
        }
        let dt = self.last_stamp.map_or(0.0, |last| ((stamp - last) as f64 / 1e9).clamp(0.0, 0.05));
        self.last_stamp = Some(stamp);
        Fed::Estimate(self.update(state, dt))
    }

    /// Restarts the filter at rest at `position`.
    pub fn reset(&mut self, position: Vector3<f64>) {
        self.velocity = Vector3::zeros();
        self.covariance = Matrix3::identity();
        self.position = position;
    }

    /// Stance per leg: foot forces are matched to legs by foot name, never by position.
    pub fn contacts(&self, state: &LowState) -> [bool; 4] {
        let mut contacts = [false; 4];
        for (k, name) in state.foot_names.iter().enumerate() {
            if let Some(leg) = self.foot_names.iter().position(|n| n == name) {
                contacts[leg] = state.foot_force[k] > self.config.contact_force;
            }
        }
        contacts
    }

    /// One filter step with the state of this tick, `dt` seconds after the previous one.
    pub fn update(&mut self, state: &LowState, dt: f64) -> BaseEstimate {
        let o = &state.imu_orientation;
        let orientation = UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z));
        let g = &state.imu_angular_velocity;
        let omega = Vector3::new(g.x, g.y, g.z);
        let f = &state.imu_linear_acceleration;
        // The accelerometer measures specific force: acceleration minus gravity.
        let acceleration = orientation * Vector3::new(f.x, f.y, f.z) + GRAVITY;
        self.velocity += acceleration * dt;
        self.covariance += Matrix3::identity() * (self.config.accel_noise * dt);

        let contacts = self.contacts(state);
        let q: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        for measured in self.leg_velocities(&q, state, &orientation, &omega, contacts) {
            self.correct(&measured);
        }
        self.position += self.velocity * dt;
        BaseEstimate {
            orientation,
            angular_velocity: omega,
            linear_velocity_world: self.velocity,
            linear_velocity_body: orientation.inverse() * self.velocity,
            position: self.position,
            contacts,
        }
    }

    /// The base velocity (world frame) that each stance leg implies.
    fn leg_velocities(
        &self,
        q: &[f64],
        state: &LowState,
        orientation: &UnitQuaternion<f64>,
        omega: &Vector3<f64>,
        contacts: [bool; 4],
    ) -> Vec<Vector3<f64>> {
        let Ok(poses) = self.model.forward_kinematics(q) else { return Vec::new() };
        let mut out = Vec::new();
        for (leg_index, leg) in self.model.legs().iter().enumerate() {
            if !contacts[leg_index] {
                continue;
            }
            let foot = poses.get(leg.foot_link).translation.vector;
            let Ok(jacobian) = self.model.foot_jacobian(q, leg_index) else { continue };
            let dq = Vector3::from_iterator(leg.joints.iter().map(|&j| state.motor_state[j].dq));
            // The foot is a sphere rolling on the ground: its centre moves at ω_foot × (r·up)
            // while the contact point stays put (ignoring this under-reads the speed by ~8%).
            let axes_rate: Vector3<f64> =
                leg.joints.iter().zip(dq.iter()).map(|(&j, rate)| self.model.joint_axis(&poses, j) * *rate).sum();
            let foot_omega_world = orientation * (omega + axes_rate);
            let rolling = foot_omega_world.cross(&(Vector3::z() * leg.foot_radius));
            out.push(-(orientation * (omega.cross(&foot) + jacobian * dq)) + rolling);
        }
        out
    }

    /// Kalman correction with a direct measurement of the velocity (H = I).
    fn correct(&mut self, measured: &Vector3<f64>) {
        let innovation_covariance = self.covariance + Matrix3::identity() * self.config.leg_velocity_noise;
        let Some(inverse) = innovation_covariance.try_inverse() else { return };
        let gain = self.covariance * inverse;
        self.velocity += gain * (measured - self.velocity);
        self.covariance = (Matrix3::identity() - gain) * self.covariance;
    }
}
