//! The `onnx` backend: a learned locomotion policy run through the policy contract (report §3.2.1's
//! robust baseline interface: named proprioceptive terms, a 10-frame history, q* = q0 + scale·a).
//! The observation is built from named terms in the order and with the scales the contract
//! gives; joints are matched to the robot by name. A policy whose contract asks for `gait_clock`
//! or `gait_integral` gets the state of a model-based trot stepped beside it on the same inputs
//! (its teacher's phase and integral term).

use std::f64::consts::TAU;
use std::path::Path;

use abot_estimator::BaseEstimate;
use abot_msgs::abot_msgs::msg::LowState;
use abot_policy::contract::ObservationSpec;
use abot_policy::{action_to_targets, Engine, FrameHistory, JointMapping, OnnxModel};
use abot_robot::RobotModel;
use nalgebra::Vector3;

use crate::{GaitMode, JointCommand, LocomotionBackend, TrotGait};

/// The contract terms of the trot's state: its phase and its integral velocity term.
pub const GAIT_CLOCK: &str = "gait_clock";
pub const GAIT_INTEGRAL: &str = "gait_integral";

pub struct OnnxLocomotion {
    model: OnnxModel,
    mapping: JointMapping,
    observation: ObservationSpec,
    history: FrameHistory,
    /// The previous action, in the policy's joint order.
    last_action: Vec<f32>,
    n: usize,
    /// The trot whose state `gait_clock` and `gait_integral` are, when the contract has them.
    clock: Option<TrotGait>,
}

impl OnnxLocomotion {
    /// Loads a locomotion policy, refusing one whose contract does not fit `robot` or `rate_hz`.
    pub fn load(path: &Path, robot: &RobotModel, rate_hz: f64) -> Result<Self, String> {
        Self::load_with(path, robot, rate_hz, &Engine::Tract, None)
    }

    /// [`Self::load`] on `engine`; `clock` is the trot for a contract with `gait_clock` or
    /// `gait_integral` (the runner's own gait configuration), which such a policy cannot run
    /// without.
    pub fn load_with(
        path: &Path,
        robot: &RobotModel,
        rate_hz: f64,
        engine: &Engine,
        clock: Option<TrotGait>,
    ) -> Result<Self, String> {
        let model = OnnxModel::load_with(path, engine).map_err(|e| e.to_string())?;
        let contract = &model.contract;
        let mapping = contract.validate(robot).map_err(|e| format!("{}: {e}", path.display()))?;
        if contract.kind != "locomotion" {
            return Err(format!(
                "{}: policy contract: field `kind`: `{}`, expected `locomotion`",
                path.display(),
                contract.kind
            ));
        }
        if (contract.rate_hz - rate_hz).abs() > 1e-9 {
            return Err(format!(
                "{}: policy contract: field `rate_hz`: the policy runs at {} Hz, the runner at {rate_hz} Hz",
                path.display(),
                contract.rate_hz
            ));
        }
        let observation = contract.observation.clone().expect("validated: locomotion has an observation");
        let trot_terms = observation.terms.iter().any(|t| t.name == GAIT_CLOCK || t.name == GAIT_INTEGRAL);
        let clock = match (trot_terms, clock) {
            (true, None) => {
                return Err(format!(
                "{}: the policy observes the trot's state (`{GAIT_CLOCK}`, `{GAIT_INTEGRAL}`) and no trot was given",
                path.display()
            ))
            }
            (true, clock) => clock,
            (false, _) => None,
        };
        let n = robot.num_joints();
        Ok(OnnxLocomotion {
            history: FrameHistory::new(observation.history, observation.frame_dim()),
            observation,
            mapping,
            last_action: vec![0.0; n],
            n,
            model,
            clock,
        })
    }

    /// One observation frame: the contract's terms, in its order, scaled.
    pub fn frame(&self, state: &LowState, estimate: &BaseEstimate, command: Vector3<f64>) -> Vec<f32> {
        let c = &self.model.contract;
        let q: Vec<f64> = state.motor_state.iter().map(|m| m.q).collect();
        let dq: Vec<f64> = state.motor_state.iter().map(|m| m.dq).collect();
        let q = self.mapping.urdf_to_policy(&q);
        let dq = self.mapping.urdf_to_policy(&dq);
        let gravity = estimate.orientation.inverse() * Vector3::new(0.0, 0.0, -1.0);
        let mut frame = Vec::with_capacity(self.observation.frame_dim());
        for term in &self.observation.terms {
            let raw: Vec<f64> = match term.name.as_str() {
                "base_linear_velocity" => estimate.linear_velocity_body.iter().copied().collect(),
                "base_angular_velocity" => estimate.angular_velocity.iter().copied().collect(),
                "projected_gravity" => gravity.iter().copied().collect(),
                "velocity_command" => command.iter().copied().collect(),
                "joint_position" => q.iter().zip(&c.default_pose).map(|(q, q0)| q - q0).collect(),
                "joint_velocity" => dq.clone(),
                "last_action" => self.last_action.iter().map(|a| f64::from(*a)).collect(),
                GAIT_CLOCK => match self.clock.as_ref().expect("validated at load: a clock is there") {
                    gait if gait.mode() == GaitMode::Standing => vec![0.0, 0.0],
                    gait => vec![(TAU * gait.phase()).sin(), (TAU * gait.phase()).cos()],
                },
                GAIT_INTEGRAL => self
                    .clock
                    .as_ref()
                    .expect("validated at load: a clock is there")
                    .integral()
                    .iter()
                    .copied()
                    .collect(),
                other => unreachable!("validated term `{other}`"),
            };
            let scale = term.scale.as_ref().expect("validated: locomotion terms have scales");
            frame.extend(raw.iter().zip(scale).map(|(v, s)| (v * s) as f32));
        }
        frame
    }

    /// The stacked observation the next step would feed the network.
    pub fn stacked_history(&self) -> Vec<f32> {
        self.history.stacked()
    }
}

impl LocomotionBackend for OnnxLocomotion {
    fn name(&self) -> &'static str {
        "onnx"
    }

    fn mode(&self) -> &'static str {
        "policy"
    }

    fn observation(&self) -> Option<Vec<f32>> {
        Some(self.history.stacked())
    }

    /// The network's history follows the robot all along; the clock's trot starts from standing
    /// as its teacher does.
    fn take_over(&mut self) {
        if let Some(clock) = &mut self.clock {
            LocomotionBackend::take_over(clock);
        }
    }

    fn step(
        &mut self,
        state: &LowState,
        estimate: &BaseEstimate,
        command: Vector3<f64>,
        active: bool,
        dt: f64,
        // A blind policy: the network takes no height map (the clock's trot sees what its
        // teacher would).
        terrain: Option<&crate::TerrainView>,
    ) -> Result<JointCommand, String> {
        if let Some(clock) = &mut self.clock {
            LocomotionBackend::step(clock, state, estimate, command, active, dt, terrain)?;
        }
        let frame = self.frame(state, estimate, command);
        self.history.push(frame);
        let obs = self.history.stacked();
        let outputs = self.model.run(&[("obs", &obs)]).map_err(|e| e.to_string())?;
        let action = outputs["action"].clone();
        let c = &self.model.contract;
        let q = action_to_targets(&c.default_pose, c.action_scale, &action);
        self.last_action = action;
        Ok(JointCommand {
            q: self.mapping.policy_to_urdf(&q),
            dq: vec![0.0; self.n],
            kp: self.mapping.policy_to_urdf(&c.kp),
            kd: self.mapping.policy_to_urdf(&c.kd),
            tau_ff: vec![0.0; self.n],
        })
    }
}
