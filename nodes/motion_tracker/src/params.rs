//! The tracker's parameters → its core, for the node and for the training bindings (one reading
//! of the launch config for both).

use std::path::Path;

use abot_runtime::Parameters;
use anyhow::{bail, Result};

use crate::flow::FlowPolicy;
use crate::tracker::{Backend, FlowState, TrackerCore};
use crate::Library;

/// The `flow` backend's default policy folder: the student trained in the project
/// (policies/README.md). The random-weight fixture `policies/tracking_random` is for tests only.
pub const DEFAULT_FLOW_POLICY: &str = "policies/tracking_student";

/// The policies' engine: parameters `engine` (`tract`, the default, or `onnxruntime`) and
/// `onnxruntime_library` (default: `ORT_DYLIB_PATH`, else the venv's onnxruntime wheel).
pub fn engine(p: &mut Parameters) -> Result<abot_policy::Engine> {
    let name: String = p.get("engine", "tract".to_string())?;
    let library: Option<String> = p.get("onnxruntime_library", None)?;
    abot_policy::Engine::parse(&name, library.as_deref().map(Path::new))
        .map_err(|e| anyhow::anyhow!("parameter `engine`: {e}"))
}

/// The core the parameters describe: robot, motion library, backend (`reference` or `flow` with
/// its policy folder, noise seed and engine).
pub fn core(p: &mut Parameters) -> Result<TrackerCore> {
    let model = p.robot()?;
    let library = Library::load(Path::new(&p.get("motions", "motions".to_string())?), &model)?;
    let rate_hz = model.profile().rates.decision_hz;
    // The `flow` backend's policy folder and noise seed, declared whatever the backend.
    let folder: String = p.get("policy", DEFAULT_FLOW_POLICY.to_string())?;
    let seed: u64 = p.get("seed", 0)?;
    let engine = engine(p)?;
    let backend = match p.get("backend", "reference".to_string())?.as_str() {
        "reference" => Backend::Reference { kp: model.profile().gains.stand.kp, kd: model.profile().gains.stand.kd },
        "flow" => {
            let policy =
                FlowPolicy::load_with(Path::new(&folder), &model, seed, &engine).map_err(anyhow::Error::msg)?;
            log::info!("flow policy {folder} on {}", engine.name());
            if (policy.contract.rate_hz - rate_hz).abs() > 1e-9 {
                bail!(
                    "policy contract: field `rate_hz`: {} Hz, the tracker runs at {rate_hz} Hz",
                    policy.contract.rate_hz
                );
            }
            Backend::Flow(Box::new(FlowState::new(policy)))
        }
        other => bail!("parameter `backend`: unknown backend `{other}` (reference, flow)"),
    };
    Ok(TrackerCore::new(model, library, backend, rate_hz))
}
