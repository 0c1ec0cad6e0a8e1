//! The weighted whole-body objective of report §3.3.2, solved for one hand target:
//!
//! min over (base pose, q) of ‖W_F(p_F − p_h)‖² + Σ_{i∈S} w_i²‖p_i − p_i⁰‖² + ‖W_q(q − q⁰)‖²
//!
//! with p_F the active front foot, S the three support feet and the base (position and orientation)
//! near their standing values, and q⁰ the nominal posture. One term is ours: the CoM over the
//! centroid of the support feet, because the model-based tracker plays the reference as it is (the
//! report trains a tracking policy that learns the balance). Levenberg–Marquardt on the analytic
//! Jacobians of the robot crate, floating base included, joints kept inside their URDF limits by
//! projection. Everything is in the standing world frame: base level at the standing height above
//! the origin, feet on their planted spots.

use abot_robot::{support_margin, RobotModel};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Matrix3xX, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Weights of the objective's terms (report §3.3.2: W_F, w_i, W_q; the CoM term is ours).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Weights {
    /// W_F, the active foot on the target (1/m).
    pub active_foot: f64,
    /// w_i of the support feet on their planted spots (1/m).
    pub support_feet: f64,
    /// The CoM's ground projection on the support centroid (1/m).
    pub com: f64,
    /// w_i of the base site: its position near standing (1/m).
    pub base_position: f64,
    /// The base orientation near level, standing heading (1/rad).
    pub base_orientation: f64,
    /// W_q, every joint near the nominal posture (1/rad).
    pub posture: f64,
}

impl Default for Weights {
    fn default() -> Self {
        // Feet first (a slipping support foot or a missed hand is a failure), balance next, the
        // regularisers small enough not to pull the foot off a reachable target.
        Weights {
            active_foot: 1.0,
            support_feet: 1.0,
            com: 0.3,
            base_position: 0.02,
            base_orientation: 0.01,
            posture: 0.003,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    pub weights: Weights,
    pub max_iterations: usize,
    /// Converged when a step moves no variable more than this (m or rad).
    pub step_tolerance: f64,
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig { weights: Weights::default(), max_iterations: 200, step_tolerance: 1e-10 }
    }
}

impl SolverConfig {
    pub fn validate(&self) -> Result<(), String> {
        let w = &self.weights;
        for (name, v) in [
            ("active_foot", w.active_foot),
            ("support_feet", w.support_feet),
            ("com", w.com),
            ("base_position", w.base_position),
            ("base_orientation", w.base_orientation),
            ("posture", w.posture),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("weights.{name}: {v} is not a weight (finite, ≥ 0)"));
            }
        }
        if w.active_foot <= 0.0 || w.support_feet <= 0.0 {
            return Err("weights.active_foot and weights.support_feet must be positive".into());
        }
        if self.max_iterations == 0 {
            return Err("max_iterations: 0".into());
        }
        if !(self.step_tolerance.is_finite() && self.step_tolerance > 0.0) {
            return Err(format!("step_tolerance: {} is not positive", self.step_tolerance));
        }
        Ok(())
    }
}

/// A solved pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// world ← base.
    pub root: Isometry3<f64>,
    /// Joint angles, URDF order, inside the limits.
    pub q: Vec<f64>,
    /// Where the active foot is, world frame (the target, or the nearest point the robot reaches).
    pub foot: Vector3<f64>,
    /// ‖p_F − p_h‖, m.
    pub residual: f64,
    /// The largest distance of a support foot from its planted spot, m.
    pub support_slip: f64,
    /// How far the CoM's ground projection lies inside the support triangle, m (negative: outside).
    pub com_margin: f64,
    pub iterations: usize,
}

/// Variables: base translation (3), base rotation as a world-frame rotation vector (3), joints.
const BASE: usize = 6;

pub struct WholeBodyIk {
    robot: RobotModel,
    config: SolverConfig,
    standing_root: Isometry3<f64>,
    q0: Vec<f64>,
    planted: [Vector3<f64>; 4],
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

impl WholeBodyIk {
    pub fn new(robot: RobotModel, config: SolverConfig) -> Result<Self, String> {
        config.validate()?;
        if robot.legs().len() != 4 {
            return Err(format!(
                "the whole-body IK is for a quadruped; {} has {} legs",
                robot.name(),
                robot.legs().len()
            ));
        }
        let (height, planted) = robot.standing();
        let q0 = robot.nominal_pose();
        Ok(WholeBodyIk { standing_root: Isometry3::translation(0.0, 0.0, height), q0, planted, robot, config })
    }

    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// world ← base of the standing robot.
    pub fn standing_root(&self) -> &Isometry3<f64> {
        &self.standing_root
    }

    /// The feet's planted spots, world frame, model leg order.
    pub fn planted(&self) -> &[Vector3<f64>; 4] {
        &self.planted
    }

    fn support(&self, leg: usize) -> impl Iterator<Item = usize> {
        (0..4).filter(move |&l| l != leg)
    }

    /// The support centroid and triangle for an active `leg`.
    fn support_polygon(&self, leg: usize) -> Vec<Vector2<f64>> {
        self.support(leg).map(|l| self.planted[l].xy()).collect()
    }

    /// Residuals and, when asked, their Jacobian at (root, q) for the active `leg` and a world
    /// `target`.
    fn linearise(
        &self,
        leg: usize,
        target: &Vector3<f64>,
        root: &Isometry3<f64>,
        q: &[f64],
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        let w = &self.config.weights;
        let n = self.robot.num_joints();
        let poses = self.robot.forward_kinematics(q).expect("q is finite and the right length");
        let rotation = root.rotation.to_rotation_matrix();
        let mut r = DVector::zeros(rows(n));
        // A point given in base coordinates with its base-frame Jacobian: world position, and the
        // Jacobian rows d(world)/d(translation, rotation vector, q) scaled by `weight` from `row`.
        let world_point = |jacobian: &mut Option<&mut DMatrix<f64>>,
                           row: usize,
                           rows_used: usize,
                           weight: f64,
                           p_base: Vector3<f64>,
                           j_base: &dyn Fn() -> Matrix3xX<f64>| {
            let p_rotated = rotation * p_base;
            if let Some(jac) = jacobian.as_deref_mut() {
                let mut block = DMatrix::zeros(3, BASE + n);
                block.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
                block.fixed_view_mut::<3, 3>(0, 3).copy_from(&-skew(&p_rotated));
                block.view_mut((0, BASE), (3, n)).copy_from(&(rotation.matrix() * j_base()));
                jac.view_mut((row, 0), (rows_used, BASE + n)).copy_from(&(block.rows(0, rows_used) * weight));
            }
            p_rotated + root.translation.vector
        };
        for (k, l) in std::iter::once(leg).chain(self.support(leg)).enumerate() {
            let foot_link = self.robot.legs()[l].foot_link;
            let p = poses.get(foot_link).translation.vector;
            let (weight, goal) = if k == 0 { (w.active_foot, *target) } else { (w.support_feet, self.planted[l]) };
            let world =
                world_point(&mut jacobian, 3 * k, 3, weight, p, &|| self.robot.point_jacobian(&poses, foot_link, &p));
            r.fixed_rows_mut::<3>(3 * k).copy_from(&((world - goal) * weight));
        }
        let row = 12;
        let centroid = self.support_polygon(leg).iter().sum::<Vector2<f64>>() / 3.0;
        let com =
            world_point(&mut jacobian, row, 2, w.com, self.robot.com_at(&poses), &|| self.robot.com_jacobian(&poses));
        r.fixed_rows_mut::<2>(row).copy_from(&((com.xy() - centroid) * w.com));
        let base = row + 2;
        r.fixed_rows_mut::<3>(base)
            .copy_from(&((root.translation.vector - self.standing_root.translation.vector) * w.base_position));
        let tilt = (root.rotation * self.standing_root.rotation.inverse()).scaled_axis();
        r.fixed_rows_mut::<3>(base + 3).copy_from(&(tilt * w.base_orientation));
        let posture = base + 6;
        for j in 0..n {
            r[posture + j] = (q[j] - self.q0[j]) * w.posture;
        }
        if let Some(jac) = jacobian {
            jac.fixed_view_mut::<3, 3>(base, 0).copy_from(&(Matrix3::identity() * w.base_position));
            jac.fixed_view_mut::<3, 3>(base + 3, 3).copy_from(&(Matrix3::identity() * w.base_orientation));
            for j in 0..n {
                jac[(posture + j, BASE + j)] = w.posture;
            }
        }
        r
    }

    fn clamp(&self, q: &mut [f64]) {
        for (j, v) in q.iter_mut().enumerate() {
            let l = self.robot.limits(j);
            *v = v.clamp(l.lower, l.upper);
        }
    }

    /// Solves for the active `leg`'s foot at `target` (world frame), from standing or from `start`
    /// (a nearby solution: a moving target converges in a few steps). A target the robot cannot
    /// reach ends at the nearest point it reaches, with the residual: never NaN.
    pub fn solve(
        &self,
        leg: usize,
        target: &Vector3<f64>,
        start: Option<(&Isometry3<f64>, &[f64])>,
    ) -> Result<Solution, String> {
        if leg >= 4 {
            return Err(format!("leg {leg}: the robot has legs 0..3"));
        }
        if target.iter().any(|v| !v.is_finite()) {
            return Err(format!("target {target:?} is not finite"));
        }
        let n = self.robot.num_joints();
        let (mut root, mut q) = match start {
            Some((root, q)) => (*root, q.to_vec()),
            None => (self.standing_root, self.q0.clone()),
        };
        self.clamp(&mut q);
        let mut jacobian = DMatrix::zeros(rows(n), BASE + n);
        let mut r = self.linearise(leg, target, &root, &q, Some(&mut jacobian));
        let mut cost = r.norm_squared();
        let mut lambda = 1e-3;
        let mut iterations = 0;
        while iterations < self.config.max_iterations {
            iterations += 1;
            let jtj = jacobian.transpose() * &jacobian;
            let gradient = jacobian.transpose() * &r;
            let mut accepted = false;
            let mut step_size = f64::INFINITY;
            // Raise the damping until a step lowers the cost (at most a few tries).
            for _ in 0..10 {
                let mut damped = jtj.clone();
                for i in 0..BASE + n {
                    damped[(i, i)] += lambda * (jtj[(i, i)] + 1e-9);
                }
                let Some(step) = damped.cholesky().map(|c| c.solve(&(-&gradient))) else {
                    lambda *= 10.0;
                    continue;
                };
                let translation = Translation3::from(step.fixed_rows::<3>(0).into_owned());
                let rotation = UnitQuaternion::from_scaled_axis(step.fixed_rows::<3>(3).into_owned());
                let trial_root = Isometry3::from_parts(
                    translation * Translation3::from(root.translation.vector),
                    rotation * root.rotation,
                );
                let mut trial_q: Vec<f64> = q.iter().enumerate().map(|(j, v)| v + step[BASE + j]).collect();
                self.clamp(&mut trial_q);
                let trial_r = self.linearise(leg, target, &trial_root, &trial_q, None);
                let trial_cost = trial_r.norm_squared();
                step_size = step.amax();
                if trial_cost < cost {
                    root = trial_root;
                    q = trial_q;
                    cost = trial_cost;
                    lambda = (lambda / 3.0).max(1e-9);
                    accepted = true;
                    break;
                }
                lambda *= 4.0;
            }
            if !accepted || step_size < self.config.step_tolerance {
                break;
            }
            r = self.linearise(leg, target, &root, &q, Some(&mut jacobian));
        }
        // The support feet exactly on their spots for the pose found (the analytic leg IK moves
        // them by the solver's last fraction of a millimetre, if that stays inside the limits).
        for l in self.support(leg) {
            let in_base = root.inverse_transform_point(&self.planted[l].into()).coords;
            if let Ok(angles) = self.robot.leg_ik(l, &in_base) {
                for (i, &j) in self.robot.legs()[l].joints.iter().enumerate() {
                    q[j] = angles[i];
                }
            }
        }
        Ok(self.describe(leg, target, root, q, iterations))
    }

    /// The measures of a pose for an active `leg` and a `target`.
    pub fn describe(
        &self,
        leg: usize,
        target: &Vector3<f64>,
        root: Isometry3<f64>,
        q: Vec<f64>,
        iterations: usize,
    ) -> Solution {
        let poses = self.robot.forward_kinematics(&q).expect("q is finite and the right length");
        let foot_world = |l: usize| {
            root.transform_point(&poses.get(self.robot.legs()[l].foot_link).translation.vector.into()).coords
        };
        let foot = foot_world(leg);
        let support_slip = self.support(leg).map(|l| (foot_world(l) - self.planted[l]).norm()).fold(0.0, f64::max);
        let com = root.transform_point(&self.robot.com_at(&poses).into()).coords;
        Solution {
            residual: (foot - target).norm(),
            support_slip,
            com_margin: support_margin(&self.support_polygon(leg), com.xy()),
            foot,
            root,
            q,
            iterations,
        }
    }
}

/// Residual rows: four feet (3 each), CoM (2), base position and orientation (3 each), joints.
fn rows(joints: usize) -> usize {
    3 * 4 + 2 + 6 + joints
}
