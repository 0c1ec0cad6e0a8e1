//! The flow-matching policy runtime of report §3.1.2: the observation encoder runs once per tick,
//! the velocity head D times by reverse Euler from a Gaussian sample
//! (a_{t−1/D} = a_t − (1/D)·v(a_t, t, o), t = 1, (D−1)/D, …, 1/D), the VAE encoder turns the
//! lookahead window into the 32-d latent μ (MCRC), and a residual head adds a bounded correction:
//! a_total = a_flow + s·clip(Δa, ±c). The two graphs are separate so the encoder is not rerun
//! for every ODE step (docs/ARCHITECTURE.md: ~0.7 ms instead of ~3.3 ms).

use std::path::Path;

use abot_policy::contract::TrackingSpec;
use abot_policy::{Engine, JointMapping, OnnxModel, PolicyContract};
use abot_robot::RobotModel;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

/// Reverse Euler from t = 1 down to 1/D: `steps` evaluations of the velocity field `v(a, t)`.
pub fn reverse_euler(mut a: Vec<f64>, steps: usize, mut v: impl FnMut(&[f64], f64) -> Vec<f64>) -> Vec<f64> {
    let h = 1.0 / steps as f64;
    for i in 0..steps {
        let t = 1.0 - i as f64 * h;
        let velocity = v(&a, t);
        for (x, dx) in a.iter_mut().zip(velocity) {
            *x -= h * dx;
        }
    }
    a
}

/// a_total = a_flow + s·clip(Δa, ±c) (§3.1.2).
pub fn compose_residual(flow: &[f64], delta: &[f64], scale: f64, clip: f64) -> Vec<f64> {
    flow.iter().zip(delta).map(|(a, d)| a + scale * d.clamp(-clip, clip)).collect()
}

/// What one tick computed (for tests and the status).
#[derive(Debug, Clone)]
pub struct FlowTick {
    pub mu: Vec<f32>,
    pub a_flow: Vec<f64>,
    pub delta: Vec<f64>,
    pub a_total: Vec<f64>,
}

pub struct FlowPolicy {
    vae: OnnxModel,
    encoder: OnnxModel,
    velocity: OnnxModel,
    residual: OnnxModel,
    pub contract: PolicyContract,
    pub spec: TrackingSpec,
    pub mapping: JointMapping,
    rng: StdRng,
}

impl FlowPolicy {
    /// Loads the four graphs from `folder`; their contracts must agree with each other and fit the
    /// robot. `seed` makes the ODE's noise, and so lockstep runs, reproducible.
    pub fn load(folder: &Path, robot: &RobotModel, seed: u64) -> Result<FlowPolicy, String> {
        Self::load_with(folder, robot, seed, &Engine::Tract)
    }

    /// [`Self::load`] on `engine`.
    pub fn load_with(folder: &Path, robot: &RobotModel, seed: u64, engine: &Engine) -> Result<FlowPolicy, String> {
        let load = |file: &str, kind: &str| -> Result<OnnxModel, String> {
            let model = OnnxModel::load_with(&folder.join(file), engine).map_err(|e| e.to_string())?;
            if model.contract.kind != kind {
                return Err(format!(
                    "{file}: policy contract: field `kind`: `{}`, expected `{kind}`",
                    model.contract.kind
                ));
            }
            model.contract.validate(robot).map_err(|e| format!("{file}: {e}"))?;
            Ok(model)
        };
        let encoder = load("flow_encoder.onnx", "tracking_flow_encoder")?;
        let velocity = load("flow_velocity.onnx", "tracking_flow_velocity")?;
        let vae = load("vae_encoder.onnx", "tracking_vae_encoder")?;
        let residual = load("residual.onnx", "tracking_residual")?;
        let contract = encoder.contract.clone();
        for (file, other) in
            [("flow_velocity.onnx", &velocity), ("vae_encoder.onnx", &vae), ("residual.onnx", &residual)]
        {
            let c = &other.contract;
            if c.joint_names != contract.joint_names
                || c.default_pose != contract.default_pose
                || c.tracking != contract.tracking
            {
                return Err(format!(
                    "{file}: its contract disagrees with flow_encoder.onnx (joints, pose or tracking)"
                ));
            }
        }
        let mapping = contract.validate(robot).map_err(|e| e.to_string())?;
        let spec = contract.tracking.clone().expect("validated: tracking models carry `tracking`");
        Ok(FlowPolicy { vae, encoder, velocity, residual, contract, spec, mapping, rng: StdRng::seed_from_u64(seed) })
    }

    /// A Gaussian sample to start the ODE from.
    pub fn noise(&mut self) -> Vec<f64> {
        (0..self.contract.joint_names.len()).map(|_| self.rng.sample::<f64, _>(StandardNormal)).collect()
    }

    /// One tick: `window` (normalized lookahead, 20 × 24), `history` (10 past 45-d blocks, oldest
    /// first), the current 45-d block, the 24-d reference command, and the ODE's start sample.
    pub fn tick(
        &mut self,
        window: &[f32],
        history: &[f32],
        proprio: &[f32],
        reference: &[f32],
        noise: &[f64],
    ) -> Result<FlowTick, String> {
        let run = |model: &mut OnnxModel, inputs: &[(&str, &[f32])], output: &str| -> Result<Vec<f32>, String> {
            let mut out = model.run(inputs).map_err(|e| format!("{}: {e}", model.path))?;
            out.remove(output).ok_or_else(|| format!("{}: no `{output}` output", model.path))
        };
        let mu = run(&mut self.vae, &[("window", window)], "mu")?;
        let obs: Vec<f32> = [history, proprio, reference, &mu].concat();
        let context = run(&mut self.encoder, &[("obs", &obs)], "context")?;
        let velocity = &mut self.velocity;
        let mut failure = None;
        let a_flow = reverse_euler(noise.to_vec(), self.spec.ode_steps, |a, t| {
            let action: Vec<f32> = a.iter().map(|x| *x as f32).collect();
            let time = [t as f32];
            match run(velocity, &[("context", &context), ("action", &action), ("t", &time)], "velocity") {
                Ok(v) => v.iter().map(|x| f64::from(*x)).collect(),
                Err(e) => {
                    failure = Some(e);
                    vec![0.0; a.len()]
                }
            }
        });
        if let Some(e) = failure {
            return Err(e);
        }
        // The ODE runs in f32 on the graph; round the state the same way between steps' inputs.
        let flow_f32: Vec<f32> = a_flow.iter().map(|x| *x as f32).collect();
        let obs69: Vec<f32> = [proprio, reference].concat();
        let delta: Vec<f64> = run(&mut self.residual, &[("obs", &obs69), ("flow_action", &flow_f32)], "delta")?
            .iter()
            .map(|x| f64::from(*x))
            .collect();
        let a_flow: Vec<f64> = flow_f32.iter().map(|x| f64::from(*x)).collect();
        let a_total = compose_residual(&a_flow, &delta, self.spec.residual_scale, self.spec.residual_clip);
        Ok(FlowTick { mu, a_flow, delta, a_total })
    }
}
