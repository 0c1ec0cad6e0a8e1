//! The policy contract: a learned policy's I/O interface, stored as JSON in the ONNX model's own
//! metadata (key `abot.policy_contract`) and checked against the robot's URDF at load, so a model
//! trained for another joint order, pose or gain set refuses to start instead of driving motors
//! wrongly. Every refusal names the field.

use std::collections::BTreeMap;

use abot_robot::RobotModel;
use serde::Deserialize;

pub const CONTRACT_KEY: &str = "abot.policy_contract";
pub const CONTRACT_FORMAT: &str = "abot-policy-contract/1";

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<usize>,
}

impl TensorSpec {
    /// Number of values (batch included; batch is 1).
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One named observation term: `dim` values, each multiplied by its `scale`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TermSpec {
    pub name: String,
    pub dim: usize,
    #[serde(default)]
    pub scale: Option<Vec<f64>>,
}

/// A stacked observation: `history` frames of the terms, oldest first.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationSpec {
    pub history: usize,
    pub order: String,
    pub terms: Vec<TermSpec>,
}

impl ObservationSpec {
    pub fn frame_dim(&self) -> usize {
        self.terms.iter().map(|t| t.dim).sum()
    }
}

/// The motion tracker's flow-matching and conditioning parameters (report §3.1.2–3.1.3).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingSpec {
    pub ode_steps: usize,
    pub residual_scale: f64,
    pub residual_clip: f64,
    pub history: usize,
    pub lookahead: usize,
    pub latent_dim: usize,
    pub proprio_terms: Vec<TermSpec>,
    pub reference_terms: Vec<TermSpec>,
    pub window_mean: Vec<f64>,
    pub window_std: Vec<f64>,
}

/// A LiDAR memory encoder's grid (report §3.2.3): the memory it was trained on. The `lidar_memory`
/// node refuses an encoder whose grid is not its own.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemorySpec {
    pub frames: usize,
    pub resolution_m: f64,
    /// The grid's extent in the heading frame, m: [min, max] along x, y and z.
    pub x_m: [f64; 2],
    pub y_m: [f64; 2],
    pub z_m: [f64; 2],
}

impl MemorySpec {
    /// Cells along (x, y, z).
    pub fn shape(&self) -> [usize; 3] {
        let n = |s: [f64; 2]| ((s[1] - s[0]) / self.resolution_m).round() as usize;
        [n(self.x_m), n(self.y_m), n(self.z_m)]
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyContract {
    pub format: String,
    pub kind: String,
    pub rate_hz: f64,
    /// The policy's joint order, by URDF joint name.
    pub joint_names: Vec<String>,
    /// q0 in `joint_names` order, rad.
    pub default_pose: Vec<f64>,
    /// q* = q0 + action_scale · a.
    pub action_scale: f64,
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
    /// Tensors by role (`obs`, `action`, ...).
    pub inputs: BTreeMap<String, TensorSpec>,
    pub outputs: BTreeMap<String, TensorSpec>,
    #[serde(default)]
    pub observation: Option<ObservationSpec>,
    #[serde(default)]
    pub tracking: Option<TrackingSpec>,
    #[serde(default)]
    pub memory: Option<MemorySpec>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ContractError {
    #[error("policy contract: field `{field}`: {message}")]
    Field { field: String, message: String },
    #[error("policy contract: {0}")]
    Other(String),
}

fn field(field: &str, message: impl Into<String>) -> ContractError {
    ContractError::Field { field: field.into(), message: message.into() }
}

/// Where each of the policy's joints is in the robot's (URDF) order.
#[derive(Debug, Clone, PartialEq)]
pub struct JointMapping {
    /// `to_urdf[k]` is the URDF index of the policy's k-th joint.
    pub to_urdf: Vec<usize>,
}

impl JointMapping {
    /// Values in the policy's order → URDF order.
    pub fn policy_to_urdf(&self, values: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; values.len()];
        for (k, &j) in self.to_urdf.iter().enumerate() {
            out[j] = values[k];
        }
        out
    }

    /// Values in URDF order → the policy's order.
    pub fn urdf_to_policy(&self, values: &[f64]) -> Vec<f64> {
        self.to_urdf.iter().map(|&j| values[j]).collect()
    }
}

/// Observation terms a locomotion policy may use, with their sizes. `base_linear_velocity` is the
/// runtime estimator's (body frame): the explicit velocity estimate of §3.2.1, from the
/// model-based estimator instead of a learned head. `gait_clock` and `gait_integral` are the
/// state of the model-based trot stepped beside the policy on the same inputs: its phase (sin,
/// cos of 2π·phase; zeros while it stands) and its integral velocity term, the teacher's state
/// that its actions depend on and the robot's do not show, for a student of the `gait` backend
/// (not inputs of the report's policies).
pub const LOCOMOTION_TERMS: [(&str, usize); 9] = [
    ("base_linear_velocity", 3),
    ("base_angular_velocity", 3),
    ("projected_gravity", 3),
    ("velocity_command", 3),
    ("joint_position", 12),
    ("joint_velocity", 12),
    ("last_action", 12),
    ("gait_clock", 2),
    ("gait_integral", 3),
];

impl PolicyContract {
    pub fn from_json(text: &str) -> Result<Self, ContractError> {
        serde_json::from_str(text).map_err(|e| ContractError::Other(format!("not a valid contract: {e}")))
    }

    pub fn input(&self, role: &str) -> Result<&TensorSpec, ContractError> {
        self.inputs.get(role).ok_or_else(|| field("inputs", format!("no `{role}` input")))
    }

    pub fn output(&self, role: &str) -> Result<&TensorSpec, ContractError> {
        self.outputs.get(role).ok_or_else(|| field("outputs", format!("no `{role}` output")))
    }

    /// Checks the contract against the robot; the mapping of the policy's joints on success.
    pub fn validate(&self, robot: &RobotModel) -> Result<JointMapping, ContractError> {
        if self.format != CONTRACT_FORMAT {
            return Err(field("format", format!("`{}`, expected `{CONTRACT_FORMAT}`", self.format)));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(field("rate_hz", format!("{} is not a control rate", self.rate_hz)));
        }
        let n = robot.num_joints();
        if self.joint_names.len() != n {
            return Err(field("joint_names", format!("{} names for the robot's {n} joints", self.joint_names.len())));
        }
        let mut to_urdf = Vec::with_capacity(n);
        for name in &self.joint_names {
            let j = robot
                .joint_index(name)
                .map_err(|_| field("joint_names", format!("`{name}` is not a joint of {}", robot.name())))?;
            if to_urdf.contains(&j) {
                return Err(field("joint_names", format!("`{name}` appears twice")));
            }
            to_urdf.push(j);
        }
        let per_joint = |name: &str, values: &[f64], lower: f64, upper: f64| -> Result<(), ContractError> {
            if values.len() != n {
                return Err(field(name, format!("{} values for {n} joints", values.len())));
            }
            if let Some((k, v)) =
                values.iter().enumerate().find(|(_, v)| !(v.is_finite() && (lower..=upper).contains(*v)))
            {
                return Err(field(name, format!("{v} for `{}` is outside [{lower}, {upper}]", self.joint_names[k])));
            }
            Ok(())
        };
        // The robot's gain limits (its profile): a contract asking for more would have every
        // command refused at the bridge.
        let max = robot.profile().gains.max;
        per_joint("kp", &self.kp, 0.0, max.kp)?;
        per_joint("kd", &self.kd, 0.0, max.kd)?;
        per_joint("default_pose", &self.default_pose, f64::MIN, f64::MAX)?;
        for (k, &j) in to_urdf.iter().enumerate() {
            let l = robot.limits(j);
            let q = self.default_pose[k];
            if q < l.lower || q > l.upper {
                return Err(field(
                    "default_pose",
                    format!(
                        "{q} rad for `{}` is outside its URDF limits [{}, {}]",
                        self.joint_names[k], l.lower, l.upper
                    ),
                ));
            }
        }
        if !(self.action_scale.is_finite() && self.action_scale > 0.0 && self.action_scale <= 2.0) {
            return Err(field("action_scale", format!("{} is not a plausible scale", self.action_scale)));
        }
        for (role, spec) in self.inputs.iter().chain(&self.outputs) {
            if spec.shape.is_empty() || spec.shape.contains(&0) || spec.shape[0] != 1 {
                return Err(field(
                    &format!("{role}.shape"),
                    format!("{:?}: batch 1 and static sizes needed", spec.shape),
                ));
            }
        }
        match self.kind.as_str() {
            "locomotion" => self.validate_locomotion(n)?,
            "tracking_flow_encoder" | "tracking_flow_velocity" | "tracking_vae_encoder" | "tracking_residual" => {
                self.validate_tracking(n)?
            }
            "lidar_memory_encoder" => self.validate_memory()?,
            other => return Err(field("kind", format!("unknown kind `{other}`"))),
        }
        Ok(JointMapping { to_urdf })
    }

    fn validate_locomotion(&self, joints: usize) -> Result<(), ContractError> {
        let obs = self.observation.as_ref().ok_or_else(|| field("observation", "a locomotion policy needs one"))?;
        if obs.order != "oldest_first" {
            return Err(field("observation.order", format!("`{}`, expected `oldest_first`", obs.order)));
        }
        if !(1..=100).contains(&obs.history) {
            return Err(field("observation.history", format!("{} frames", obs.history)));
        }
        for (k, term) in obs.terms.iter().enumerate() {
            let at = format!("observation.terms[{k}]");
            let Some((_, dim)) = LOCOMOTION_TERMS.iter().find(|(name, _)| *name == term.name) else {
                let known: Vec<&str> = LOCOMOTION_TERMS.iter().map(|(n, _)| *n).collect();
                return Err(field(
                    &format!("{at}.name"),
                    format!("unknown term `{}` (known: {})", term.name, known.join(", ")),
                ));
            };
            if term.dim != *dim {
                return Err(field(&format!("{at}.dim"), format!("`{}` has {dim} values, not {}", term.name, term.dim)));
            }
            match &term.scale {
                Some(scale) if scale.len() == term.dim && scale.iter().all(|s| s.is_finite()) => {}
                _ => return Err(field(&format!("{at}.scale"), format!("needs {} finite values", term.dim))),
            }
        }
        let want = obs.frame_dim() * obs.history;
        let input = self.input("obs")?;
        if input.len() != want {
            return Err(field(
                "inputs.obs.shape",
                format!(
                    "{:?} holds {} values; {} frames of {} are {want}",
                    input.shape,
                    input.len(),
                    obs.history,
                    obs.frame_dim()
                ),
            ));
        }
        let action = self.output("action")?;
        if action.len() != joints {
            return Err(field("outputs.action.shape", format!("{:?}: one action per joint ({joints})", action.shape)));
        }
        Ok(())
    }

    /// A LiDAR memory encoder: `memory` [1, frames, nz, ny, nx] (occupancy, newest frame first)
    /// and `scan_age` [1, frames] in, `latent` [1, d] out.
    fn validate_memory(&self) -> Result<(), ContractError> {
        let m = self.memory.as_ref().ok_or_else(|| field("memory", "a LiDAR memory encoder needs one"))?;
        if !(m.resolution_m.is_finite() && m.resolution_m > 0.0) || m.frames == 0 {
            return Err(field("memory", format!("{m:?}")));
        }
        let [nx, ny, nz] = m.shape();
        let want = [("memory", vec![1, m.frames, nz, ny, nx], false), ("scan_age", vec![1, m.frames], false)];
        for (role, shape, _) in want {
            let spec = self.input(role)?;
            if spec.shape != shape {
                return Err(field(&format!("inputs.{role}.shape"), format!("{:?}, expected {shape:?}", spec.shape)));
            }
        }
        let latent = self.output("latent")?;
        if latent.shape.len() != 2 {
            return Err(field("outputs.latent.shape", format!("{:?}, expected [1, d]", latent.shape)));
        }
        Ok(())
    }

    fn validate_tracking(&self, joints: usize) -> Result<(), ContractError> {
        let t = self.tracking.as_ref().ok_or_else(|| field("tracking", "a tracking model needs one"))?;
        if !(1..=50).contains(&t.ode_steps) {
            return Err(field("tracking.ode_steps", format!("{}", t.ode_steps)));
        }
        for (name, v) in [("tracking.residual_scale", t.residual_scale), ("tracking.residual_clip", t.residual_clip)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(field(name, format!("{v}")));
            }
        }
        let proprio: usize = t.proprio_terms.iter().map(|x| x.dim).sum();
        let reference: usize = t.reference_terms.iter().map(|x| x.dim).sum();
        if t.window_mean.len() != reference || t.window_std.len() != reference {
            return Err(field("tracking.window_mean", format!("window normalization needs {reference} values")));
        }
        if t.window_std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(field("tracking.window_std", "every std must be > 0"));
        }
        let expect = |role: &str, len: usize, output: bool| -> Result<(), ContractError> {
            let spec = if output { self.output(role)? } else { self.input(role)? };
            if spec.len() != len {
                let side = if output { "outputs" } else { "inputs" };
                return Err(field(&format!("{side}.{role}.shape"), format!("{:?}, expected {len} values", spec.shape)));
            }
            Ok(())
        };
        match self.kind.as_str() {
            "tracking_vae_encoder" => {
                expect("window", t.lookahead * reference, false)?;
                expect("mu", t.latent_dim, true)?;
            }
            "tracking_flow_encoder" => {
                expect("obs", t.history * proprio + proprio + reference + t.latent_dim, false)?;
            }
            "tracking_flow_velocity" => {
                expect("action", joints, false)?;
                expect("t", 1, false)?;
                expect("velocity", joints, true)?;
            }
            _ => {
                expect("obs", proprio + reference, false)?;
                expect("flow_action", joints, false)?;
                expect("delta", joints, true)?;
            }
        }
        Ok(())
    }
}
