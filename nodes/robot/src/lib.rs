//! The Tutu robot model, read from `urdf/tutu.urdf` (the one source of robot geometry) and its
//! profile `urdf/tutu.yaml` (motor order, poses, gains, rates): joint table by name with limits,
//! named poses, forward kinematics of every link, foot Jacobians,
//! analytic leg IK and gravity-compensation torques for a given set of stance feet.
//!
//! All poses are in the base frame unless a function says otherwise.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix3xX, Point3, Translation3, UnitQuaternion, Vector2, Vector3,
};

mod command;
mod leg_ik;
pub mod profile;
pub mod tf;

pub use command::{JointCommand, NamedTargets};
pub use leg_ik::LegGeometry;

/// How far `p` lies inside the convex polygon `poly` (its corners in any order): the smallest
/// distance to an edge's line, negative outside; −∞ for fewer than 3 corners (no support area).
pub fn support_margin(poly: &[Vector2<f64>], p: Vector2<f64>) -> f64 {
    if poly.len() < 3 {
        return f64::NEG_INFINITY;
    }
    let centre = poly.iter().sum::<Vector2<f64>>() / poly.len() as f64;
    let mut sorted = poly.to_vec();
    sorted.sort_by(|a, b| {
        let (da, db) = (a - centre, b - centre);
        da.y.atan2(da.x).total_cmp(&db.y.atan2(db.x))
    });
    (0..sorted.len())
        .map(|i| {
            let (a, b) = (sorted[i], sorted[(i + 1) % sorted.len()]);
            let edge = b - a;
            // Signed distance to the edge's line, positive inside (counter-clockwise order).
            (edge.x * (p - a).y - edge.y * (p - a).x) / edge.norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// Min-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1] (clamped outside), and ds/dτ: the one
/// easing every smooth move of the stack uses (stand-up, blends, swing feet, clip keyframes).
pub fn min_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    (10.0 * t3 - 15.0 * t3 * t + 6.0 * t3 * t2, 30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2)
}

/// The angle between the base's up axis and the world's, deg (0 level, 180 on its back): the one
/// tilt of the arbiter's fault guard, `abot drive` and the evaluations.
pub fn tilt_deg(orientation: &UnitQuaternion<f64>) -> f64 {
    (orientation * Vector3::z()).z.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The base's roll and pitch alone: the level frame (gravity-aligned, the base's heading) ← base.
pub fn level(orientation: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let (_, _, yaw) = orientation.euler_angles();
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw) * orientation
}

/// Leg names in the model's leg order.
pub const LEG_NAMES: [&str; 4] = ["FL", "FR", "RL", "RR"];

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    #[error("URDF: {0}")]
    Urdf(String),
    #[error("unknown joint `{0}`")]
    UnknownJoint(String),
    #[error("unknown link `{0}`")]
    UnknownLink(String),
    #[error("expected {expected} joint values, got {got}")]
    WrongLength { expected: usize, got: usize },
    #[error("leg {leg}: target ({x:.4}, {y:.4}, {z:.4}) is out of reach: {why}")]
    Unreachable { leg: String, x: f64, y: f64, z: f64, why: &'static str },
    #[error("leg {leg}: IK solution puts `{joint}` at {value:.4} rad, outside [{lower:.4}, {upper:.4}]")]
    OutsideLimits { leg: String, joint: String, value: f64, lower: f64, upper: f64 },
    #[error("non-finite input: {0}")]
    NonFinite(&'static str),
    #[error("robot profile: {0}")]
    Profile(String),
}

/// Limits of an actuated joint, from the URDF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub lower: f64,
    pub upper: f64,
    /// Nm
    pub effort: f64,
    /// rad/s
    pub velocity: f64,
}

impl JointLimits {
    /// How far `q` lies past the position range (rad; negative: inside, by the distance to the
    /// nearer limit).
    pub fn position_excess(&self, q: f64) -> f64 {
        (self.lower - q).max(q - self.upper)
    }
}

#[derive(Debug, Clone)]
enum JointKind {
    Revolute { axis: Vector3<f64>, actuated_index: usize },
    Fixed,
}

/// One URDF joint: the link it hangs from, its fixed origin and its motion.
#[derive(Debug, Clone)]
struct TreeJoint {
    parent_link: usize,
    origin: Isometry3<f64>,
    kind: JointKind,
}

#[derive(Debug, Clone)]
struct Link {
    name: String,
    /// The joint that connects this link to its parent; None for the root.
    parent_joint: Option<usize>,
    mass: f64,
    /// Centre of mass in the link frame.
    com: Vector3<f64>,
    /// Radius of the link's collision sphere, if it has one.
    contact_sphere: Option<f64>,
}

/// One leg: its joint indices in the actuated order, the foot link and its analytic geometry.
#[derive(Debug, Clone)]
pub struct Leg {
    pub name: &'static str,
    /// hip, thigh, calf indices into [`RobotModel::joint_names`].
    pub joints: [usize; 3],
    pub foot_link: usize,
    pub geometry: LegGeometry,
    /// Radius of the foot's collision sphere (0 for a point foot): the foot rolls on it.
    pub foot_radius: f64,
}

/// The kinematic and inertial model of the robot.
#[derive(Debug, Clone)]
pub struct RobotModel {
    name: String,
    links: Vec<Link>,
    joints: Vec<TreeJoint>,
    /// Links in an order where every parent comes before its children.
    topological: Vec<usize>,
    link_index: HashMap<String, usize>,
    joint_names: Vec<String>,
    joint_index: HashMap<String, usize>,
    limits: Vec<JointLimits>,
    /// For each actuated joint, the tree joint it is.
    actuated_tree_joint: Vec<usize>,
    legs: Vec<Leg>,
    total_mass: f64,
    profile: profile::RobotProfile,
    /// The URDF as read (`/robot_description`).
    urdf: std::sync::Arc<str>,
}

/// A fixed joint of the URDF: `child`'s pose in `parent`, for all time (`/tf_static`).
#[derive(Debug, Clone, PartialEq)]
pub struct FixedFrame {
    pub parent: String,
    pub child: String,
    pub pose: Isometry3<f64>,
}

/// Link poses from one FK evaluation, in the base frame.
#[derive(Debug, Clone)]
pub struct LinkPoses(Vec<Isometry3<f64>>);

impl LinkPoses {
    pub fn get(&self, link: usize) -> &Isometry3<f64> {
        &self.0[link]
    }
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]);
    Isometry3::from_parts(Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]), rotation)
}

impl RobotModel {
    /// The URDF at `path` and the robot profile beside it (same name, `.yaml`), checked against
    /// each other.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self, ModelError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Urdf(format!("{}: {e}", path.display())))?;
        let profile_path = path.with_extension("yaml");
        let profile = profile::RobotProfile::from_file(&profile_path).map_err(ModelError::Profile)?;
        Self::from_urdf_str(&text, profile).map_err(|e| {
            if let ModelError::Profile(e) = e {
                ModelError::Profile(format!("{}: {e}", profile_path.display()))
            } else {
                e
            }
        })
    }

    /// The repository's `urdf/tutu.urdf`.
    pub fn tutu() -> Self {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../urdf/tutu.urdf");
        Self::from_urdf_file(path).expect("urdf/tutu.urdf is a valid Tutu model")
    }

    /// A URDF's text with its profile.
    pub fn from_urdf_str(text: &str, profile: profile::RobotProfile) -> Result<Self, ModelError> {
        let urdf = urdf_rs::read_from_string(text).map_err(|e| ModelError::Urdf(e.to_string()))?;
        let link_index: HashMap<String, usize> =
            urdf.links.iter().enumerate().map(|(i, l)| (l.name.clone(), i)).collect();
        let mut links: Vec<Link> = urdf
            .links
            .iter()
            .map(|l| Link {
                name: l.name.clone(),
                parent_joint: None,
                mass: l.inertial.mass.value,
                com: pose(&l.inertial.origin).translation.vector,
                contact_sphere: l.collision.iter().find_map(|c| match c.geometry {
                    urdf_rs::Geometry::Sphere { radius } => Some(radius),
                    _ => None,
                }),
            })
            .collect();
        let mut joints = Vec::new();
        let mut joint_names = Vec::new();
        let mut limits = Vec::new();
        let mut actuated_tree_joint = Vec::new();
        for j in &urdf.joints {
            let parent =
                *link_index.get(&j.parent.link).ok_or_else(|| ModelError::UnknownLink(j.parent.link.clone()))?;
            let child = *link_index.get(&j.child.link).ok_or_else(|| ModelError::UnknownLink(j.child.link.clone()))?;
            if links[child].parent_joint.is_some() {
                return Err(ModelError::Urdf(format!("link `{}` has two parent joints", j.child.link)));
            }
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    let axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                    if axis.norm() < 1e-9 {
                        return Err(ModelError::Urdf(format!("joint `{}` has a zero axis", j.name)));
                    }
                    let actuated_index = joint_names.len();
                    joint_names.push(j.name.clone());
                    let (lower, upper) = if matches!(j.joint_type, urdf_rs::JointType::Continuous) {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    } else {
                        (j.limit.lower, j.limit.upper)
                    };
                    limits.push(JointLimits { lower, upper, effort: j.limit.effort, velocity: j.limit.velocity });
                    actuated_tree_joint.push(joints.len());
                    JointKind::Revolute { axis: axis.normalize(), actuated_index }
                }
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    return Err(ModelError::Urdf(format!("joint `{}`: type {other:?} is not supported", j.name)))
                }
            };
            links[child].parent_joint = Some(joints.len());
            joints.push(TreeJoint { parent_link: parent, origin: pose(&j.origin), kind });
        }
        let roots: Vec<usize> = (0..links.len()).filter(|&i| links[i].parent_joint.is_none()).collect();
        if roots.len() != 1 {
            return Err(ModelError::Urdf(format!("expected one root link, found {}", roots.len())));
        }
        // Parents before children; a cycle leaves links unplaced.
        let mut topological = roots.clone();
        let mut cursor = 0;
        while cursor < topological.len() {
            let parent = topological[cursor];
            for (i, link) in links.iter().enumerate() {
                if link.parent_joint.is_some_and(|j| joints[j].parent_link == parent) {
                    topological.push(i);
                }
            }
            cursor += 1;
        }
        if topological.len() != links.len() {
            return Err(ModelError::Urdf("the link tree has a cycle".into()));
        }
        let joint_index = joint_names.iter().enumerate().map(|(i, n)| (n.clone(), i)).collect();
        let total_mass = links.iter().map(|l| l.mass).sum();
        let mut model = RobotModel {
            name: urdf.name.clone(),
            links,
            joints,
            topological,
            link_index,
            joint_names,
            joint_index,
            limits,
            actuated_tree_joint,
            legs: Vec::new(),
            total_mass,
            profile,
            urdf: text.into(),
        };
        model.legs = LEG_NAMES.iter().map(|leg| model.find_leg(leg)).collect::<Result<_, _>>()?;
        model.check_profile().map_err(ModelError::Profile)?;
        Ok(model)
    }

    /// Every name of the profile a joint or link of the URDF, every pose inside the joint limits.
    fn check_profile(&self) -> Result<(), String> {
        let p = &self.profile;
        let mut seen = vec![false; self.num_joints()];
        for name in &p.motor_order {
            let j = self.joint_index(name).map_err(|_| format!("motor_order: `{name}` is not a joint of the URDF"))?;
            if std::mem::replace(&mut seen[j], true) {
                return Err(format!("motor_order: `{name}` appears twice"));
            }
        }
        if let Some(missing) = seen.iter().position(|s| !s) {
            return Err(format!("motor_order: joint `{}` is missing", self.joint_names[missing]));
        }
        if p.foot_order.len() != self.legs.len() {
            return Err(format!("foot_order: {} feet, the robot has {}", p.foot_order.len(), self.legs.len()));
        }
        for name in &p.foot_order {
            if !self.legs.iter().any(|l| self.links[l.foot_link].name == *name) {
                return Err(format!("foot_order: `{name}` is not a foot link of the URDF"));
            }
        }
        for (name, pose) in &p.poses {
            self.check_pose(name, pose)?;
        }
        for (name, camera) in &p.cameras {
            if !self.link_index.contains_key(&camera.link) {
                return Err(format!("cameras.{name}: `{}` is not a link of the URDF", camera.link));
            }
        }
        if let Some(lidar) = &p.lidar {
            if !self.link_index.contains_key(&lidar.link) {
                return Err(format!("lidar: `{}` is not a link of the URDF", lidar.link));
            }
        }
        Ok(())
    }

    /// A per-joint-kind pose must lie inside the limits of every joint of its kind.
    pub fn check_pose(&self, name: &str, pose: &profile::LegPose) -> Result<(), String> {
        for leg in &self.legs {
            for (&j, value) in leg.joints.iter().zip(pose.values()) {
                let l = &self.limits[j];
                if !(l.lower..=l.upper).contains(&value) {
                    return Err(format!(
                        "poses.{name}: {value} rad is outside the limits [{}, {}] of `{}`",
                        l.lower, l.upper, self.joint_names[j]
                    ));
                }
            }
        }
        Ok(())
    }

    /// The robot profile loaded with the URDF.
    pub fn profile(&self) -> &profile::RobotProfile {
        &self.profile
    }

    /// Standing on flat ground in the nominal pose, base level above the world origin: the base
    /// height and each foot's planted spot (the foot centre, a foot radius above the ground), model
    /// leg order.
    pub fn standing(&self) -> (f64, [Vector3<f64>; 4]) {
        let q0 = self.nominal_pose();
        let poses = self.forward_kinematics(&q0).expect("the nominal pose is valid");
        let feet: [Vector3<f64>; 4] = std::array::from_fn(|leg| poses.get(self.legs[leg].foot_link).translation.vector);
        let radius = self.legs[0].foot_radius;
        let height = -feet.iter().map(|p| p.z).sum::<f64>() / 4.0 + radius;
        (height, feet.map(|p| Vector3::new(p.x, p.y, radius)))
    }

    /// The driver's motor order (joint names).
    pub fn motor_order(&self) -> &[String] {
        &self.profile.motor_order
    }

    /// A named pose of the profile, in joint order.
    pub fn pose(&self, name: &str) -> Option<Vec<f64>> {
        Some(self.leg_pose(self.profile.poses.get(name)?))
    }

    /// A per-joint-kind pose on every leg, in joint order.
    pub fn leg_pose(&self, pose: &profile::LegPose) -> Vec<f64> {
        let mut q = vec![0.0; self.num_joints()];
        for leg in &self.legs {
            for (&j, value) in leg.joints.iter().zip(pose.values()) {
                q[j] = value;
            }
        }
        q
    }

    fn find_leg(&self, leg: &'static str) -> Result<Leg, ModelError> {
        let joint = |part: &str| self.joint_index(&format!("{leg}_{part}_joint"));
        let joints = [joint("hip")?, joint("thigh")?, joint("calf")?];
        let foot_name = format!("{leg}_foot");
        let foot_link = self.link_index(&foot_name)?;
        let origins = joints.map(|j| self.joints[self.actuated_tree_joint[j]].origin);
        let axes = joints.map(|j| match self.joints[self.actuated_tree_joint[j]].kind {
            JointKind::Revolute { axis, .. } => axis,
            JointKind::Fixed => unreachable!("actuated joints are revolute"),
        });
        let foot_joint =
            self.links[foot_link].parent_joint.ok_or_else(|| ModelError::Urdf(format!("{foot_name} has no parent")))?;
        let foot_origin = self.joints[foot_joint].origin;
        let geometry = LegGeometry::from_chain(leg, origins, axes, foot_origin)?;
        let foot_radius = self.links[foot_link].contact_sphere.unwrap_or(0.0);
        Ok(Leg { name: leg, joints, foot_link, geometry, foot_radius })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Actuated joint names in URDF order: the order of every joint vector in this crate.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    pub fn num_joints(&self) -> usize {
        self.joint_names.len()
    }

    pub fn joint_index(&self, name: &str) -> Result<usize, ModelError> {
        self.joint_index.get(name).copied().ok_or_else(|| ModelError::UnknownJoint(name.to_string()))
    }

    pub fn link_index(&self, name: &str) -> Result<usize, ModelError> {
        self.link_index.get(name).copied().ok_or_else(|| ModelError::UnknownLink(name.to_string()))
    }

    pub fn link_names(&self) -> impl Iterator<Item = &str> {
        self.links.iter().map(|l| l.name.as_str())
    }

    /// The root link (the trunk): every pose of this crate is in its frame.
    pub fn root_link(&self) -> &str {
        &self.links[self.topological[0]].name
    }

    /// Every fixed joint of the URDF (feet, IMU, LiDAR, cameras), parents before children.
    pub fn fixed_frames(&self) -> Vec<FixedFrame> {
        self.topological
            .iter()
            .filter_map(|&i| {
                let joint = &self.joints[self.links[i].parent_joint?];
                matches!(joint.kind, JointKind::Fixed).then(|| FixedFrame {
                    parent: self.links[joint.parent_link].name.clone(),
                    child: self.links[i].name.clone(),
                    pose: joint.origin,
                })
            })
            .collect()
    }

    /// The URDF's text, as read.
    pub fn urdf(&self) -> &str {
        &self.urdf
    }

    pub fn limits(&self, joint: usize) -> &JointLimits {
        &self.limits[joint]
    }

    pub fn legs(&self) -> &[Leg] {
        &self.legs
    }

    pub fn total_mass(&self) -> f64 {
        self.total_mass
    }

    /// Maps values given in another joint order (by name) into this model's order. Every model
    /// joint must be named exactly once.
    pub fn reorder_from(&self, names: &[String], values: &[f64]) -> Result<Vec<f64>, ModelError> {
        if names.len() != values.len() || names.len() != self.num_joints() {
            return Err(ModelError::WrongLength { expected: self.num_joints(), got: names.len().min(values.len()) });
        }
        let mut out = vec![f64::NAN; self.num_joints()];
        for (name, value) in names.iter().zip(values) {
            out[self.joint_index(name)?] = *value;
        }
        if let Some(missing) = out.iter().position(|v| v.is_nan()) {
            return Err(ModelError::UnknownJoint(format!("{} (not given)", self.joint_names[missing])));
        }
        Ok(out)
    }

    /// The nominal standing pose (the profile's `nominal`), in joint order.
    pub fn nominal_pose(&self) -> Vec<f64> {
        self.pose("nominal").expect("the profile was checked to have `nominal`")
    }

    fn check_q(&self, q: &[f64]) -> Result<(), ModelError> {
        if q.len() != self.num_joints() {
            return Err(ModelError::WrongLength { expected: self.num_joints(), got: q.len() });
        }
        if q.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite("joint positions"));
        }
        Ok(())
    }

    /// Pose of every link in the base (root) frame.
    pub fn forward_kinematics(&self, q: &[f64]) -> Result<LinkPoses, ModelError> {
        self.check_q(q)?;
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        for &link in &self.topological {
            let Some(j) = self.links[link].parent_joint else { continue };
            let joint = &self.joints[j];
            let motion = match joint.kind {
                JointKind::Revolute { axis, actuated_index } => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_scaled_axis(axis * q[actuated_index]),
                ),
                JointKind::Fixed => Isometry3::identity(),
            };
            poses[link] = poses[joint.parent_link] * joint.origin * motion;
        }
        Ok(LinkPoses(poses))
    }

    /// Pose of one link by name, in the base frame.
    pub fn link_pose(&self, q: &[f64], link: &str) -> Result<Isometry3<f64>, ModelError> {
        let index = self.link_index(link)?;
        Ok(*self.forward_kinematics(q)?.get(index))
    }

    /// Foot position of a leg in the base frame.
    pub fn foot_position(&self, q: &[f64], leg: usize) -> Result<Vector3<f64>, ModelError> {
        Ok(self.forward_kinematics(q)?.get(self.legs[leg].foot_link).translation.vector)
    }

    /// Axis of an actuated joint in the base frame, for these link poses.
    pub fn joint_axis(&self, poses: &LinkPoses, joint: usize) -> Vector3<f64> {
        self.joint_axis_in_base(poses, joint).0
    }

    /// Axis and origin of an actuated joint in the base frame, for these link poses.
    fn joint_axis_in_base(&self, poses: &LinkPoses, joint: usize) -> (Vector3<f64>, Vector3<f64>) {
        let tree_joint = &self.joints[self.actuated_tree_joint[joint]];
        let JointKind::Revolute { axis, .. } = tree_joint.kind else { unreachable!("actuated joints are revolute") };
        let frame = poses.get(tree_joint.parent_link) * tree_joint.origin;
        (frame.rotation * axis, frame.translation.vector)
    }

    /// d(foot position in base)/d(hip, thigh, calf) of one leg: columns axis × (foot − joint origin).
    pub fn foot_jacobian(&self, q: &[f64], leg: usize) -> Result<Matrix3<f64>, ModelError> {
        let poses = self.forward_kinematics(q)?;
        Ok(self.foot_jacobian_at(&poses, leg))
    }

    fn foot_jacobian_at(&self, poses: &LinkPoses, leg: usize) -> Matrix3<f64> {
        let leg = &self.legs[leg];
        let foot = poses.get(leg.foot_link).translation.vector;
        let mut jacobian = Matrix3::zeros();
        for (column, &joint) in leg.joints.iter().enumerate() {
            let (axis, origin) = self.joint_axis_in_base(poses, joint);
            jacobian.set_column(column, &axis.cross(&(foot - origin)));
        }
        jacobian
    }

    /// d(point in base)/dq (3 × joints) of a point fixed on `link`, given in base coordinates at
    /// these link poses: columns axis × (point − joint origin) for the joints between the link and
    /// the base, zero for the others.
    pub fn point_jacobian(&self, poses: &LinkPoses, link: usize, point: &Vector3<f64>) -> Matrix3xX<f64> {
        let mut jacobian = Matrix3xX::zeros(self.num_joints());
        for joint in self.actuated_ancestors(link) {
            let (axis, origin) = self.joint_axis_in_base(poses, joint);
            jacobian.set_column(joint, &axis.cross(&(point - origin)));
        }
        jacobian
    }

    /// Centre of mass of the whole robot in the base frame, at these link poses.
    pub fn com_at(&self, poses: &LinkPoses) -> Vector3<f64> {
        let weighted: Vector3<f64> =
            self.links.iter().enumerate().map(|(i, l)| (poses.get(i) * Point3::from(l.com)).coords * l.mass).sum();
        weighted / self.total_mass
    }

    /// d(CoM in base)/dq (3 × joints) at these link poses: the mass-weighted mean of every link's
    /// CoM Jacobian.
    pub fn com_jacobian(&self, poses: &LinkPoses) -> Matrix3xX<f64> {
        let mut jacobian = Matrix3xX::zeros(self.num_joints());
        for (i, link) in self.links.iter().enumerate() {
            if link.mass > 0.0 {
                let com = (poses.get(i) * Point3::from(link.com)).coords;
                jacobian += self.point_jacobian(poses, i, &com) * (link.mass / self.total_mass);
            }
        }
        jacobian
    }

    /// Analytic IK of one leg: the (hip, thigh, calf) angles that put the foot at `target` (base
    /// frame), knee bent backwards. Unreachable targets and solutions outside the joint limits are
    /// errors, never NaN.
    pub fn leg_ik(&self, leg: usize, target: &Vector3<f64>) -> Result<[f64; 3], ModelError> {
        let l = &self.legs[leg];
        let angles = l.geometry.solve(target)?;
        for (k, &joint) in l.joints.iter().enumerate() {
            let lim = &self.limits[joint];
            if angles[k] < lim.lower || angles[k] > lim.upper {
                return Err(ModelError::OutsideLimits {
                    leg: l.name.to_string(),
                    joint: self.joint_names[joint].clone(),
                    value: angles[k],
                    lower: lim.lower,
                    upper: lim.upper,
                });
            }
        }
        Ok(angles)
    }

    /// Centre of mass of the whole robot in the base frame.
    pub fn center_of_mass(&self, q: &[f64]) -> Result<Vector3<f64>, ModelError> {
        let poses = self.forward_kinematics(q)?;
        Ok(self.com_at(&poses))
    }

    /// Joint torques that hold the robot still against gravity with the weight carried by the
    /// `stance` feet. `base_orientation` is world ← base (from the IMU). Ground forces are vertical
    /// and distributed so the moments about the CoM balance (least norm); swing legs only hold
    /// their own links. Returns (torques in joint order, vertical force per foot in N).
    pub fn gravity_compensation(
        &self,
        q: &[f64],
        base_orientation: &UnitQuaternion<f64>,
        stance: [bool; 4],
    ) -> Result<(Vec<f64>, [f64; 4]), ModelError> {
        let poses = self.forward_kinematics(q)?;
        let to_base = base_orientation.inverse();
        let gravity_base = to_base * Vector3::new(0.0, 0.0, -GRAVITY);
        let up_base = to_base * Vector3::z();
        let forces = self.stance_forces(&poses, base_orientation, stance);
        let mut tau = vec![0.0; self.num_joints()];
        // Gravity on each link acts on every actuated joint between it and the base.
        for (i, link) in self.links.iter().enumerate() {
            let weight = gravity_base * link.mass;
            let com = (poses.get(i) * Point3::from(link.com)).coords;
            for joint in self.actuated_ancestors(i) {
                let (axis, origin) = self.joint_axis_in_base(&poses, joint);
                tau[joint] -= axis.dot(&(com - origin).cross(&weight));
            }
        }
        for (leg_index, leg) in self.legs.iter().enumerate() {
            let ground = up_base * forces[leg_index];
            let contribution = self.foot_jacobian_at(&poses, leg_index).transpose() * ground;
            for (k, &joint) in leg.joints.iter().enumerate() {
                tau[joint] -= contribution[k];
            }
        }
        Ok((tau, forces))
    }

    fn actuated_ancestors(&self, mut link: usize) -> Vec<usize> {
        let mut out = Vec::new();
        while let Some(j) = self.links[link].parent_joint {
            if let JointKind::Revolute { actuated_index, .. } = self.joints[j].kind {
                out.push(actuated_index);
            }
            link = self.joints[j].parent_link;
        }
        out
    }

    /// Vertical ground force per foot: exactly Σf = m·g, and the moment about the CoM as small as
    /// the stance allows (zero when the CoM is inside the support), least norm among the rest.
    fn stance_forces(&self, poses: &LinkPoses, base_orientation: &UnitQuaternion<f64>, stance: [bool; 4]) -> [f64; 4] {
        let com = base_orientation * self.com_at(poses);
        let feet: Vec<(usize, Vector3<f64>)> = (0..self.legs.len())
            .filter(|&l| stance[l])
            .map(|l| (l, base_orientation * poses.get(self.legs[l].foot_link).translation.vector))
            .collect();
        let mut out = [0.0; 4];
        if feet.is_empty() {
            return out;
        }
        // Least squares of [w·1ᵀ; moment x; moment y] f = [w·m·g; 0; 0]: exact when the CoM is over
        // the support, and with the large w the weight is always carried in full.
        const SUM_WEIGHT: f64 = 1e6;
        let mut a = DMatrix::zeros(3, feet.len());
        for (column, (_, p)) in feet.iter().enumerate() {
            a[(0, column)] = SUM_WEIGHT;
            a[(1, column)] = p.x - com.x;
            a[(2, column)] = p.y - com.y;
        }
        let b = DVector::from_vec(vec![SUM_WEIGHT * self.total_mass * GRAVITY, 0.0, 0.0]);
        let f = a.svd(true, true).solve(&b, 1e-12).unwrap_or_else(|_| DVector::zeros(feet.len()));
        for (k, (leg, _)) in feet.iter().enumerate() {
            out[*leg] = f[k];
        }
        out
    }
}

/// The pose of an odometry message (`pose.pose`: the child frame in the odometry frame); None when
/// a value is not finite or the quaternion is far from unit length.
pub fn pose_of(odom: &abot_msgs::nav_msgs::msg::Odometry) -> Option<Isometry3<f64>> {
    let (p, o) = (&odom.pose.pose.position, &odom.pose.pose.orientation);
    let values = [p.x, p.y, p.z, o.w, o.x, o.y, o.z];
    if values.iter().any(|v| !v.is_finite()) || (o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z) < 0.5 {
        return None;
    }
    Some(Isometry3::from_parts(
        nalgebra::Translation3::new(p.x, p.y, p.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z)),
    ))
}
