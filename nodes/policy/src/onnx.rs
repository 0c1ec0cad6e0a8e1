//! An ONNX model run by tract, with its contract read from the model's own metadata. Inputs and
//! outputs are addressed by the contract's roles and matched to the graph by tensor name.

use std::collections::BTreeMap;
use std::path::Path;

use tract_onnx::prelude::*;

use crate::contract::{ContractError, PolicyContract, CONTRACT_KEY};

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{path}: {message}")]
    Load { path: String, message: String },
    #[error("{path}: {source}")]
    Contract { path: String, source: ContractError },
    #[error("inference: {0}")]
    Run(String),
}

/// A loaded model, ready to run.
pub struct OnnxModel {
    pub contract: PolicyContract,
    pub path: String,
    /// Contract input roles in the graph's input order.
    input_roles: Vec<String>,
    /// Contract output roles in the graph's output order.
    output_roles: Vec<String>,
    state: TypedSimpleState,
}

impl std::fmt::Debug for OnnxModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxModel").field("path", &self.path).field("kind", &self.contract.kind).finish()
    }
}

/// Reads only the contract of a model file (no graph optimization).
pub fn read_contract(path: &Path) -> Result<PolicyContract, PolicyError> {
    let display = path.display().to_string();
    let load = |message: String| PolicyError::Load { path: display.clone(), message };
    let proto = tract_onnx::onnx().proto_model_for_path(path).map_err(|e| load(format!("not an ONNX model: {e}")))?;
    let entry = proto
        .metadata_props
        .iter()
        .find(|p| p.key == CONTRACT_KEY)
        .ok_or_else(|| load(format!("no policy contract (metadata `{CONTRACT_KEY}`)")))?;
    PolicyContract::from_json(&entry.value).map_err(|source| PolicyError::Contract { path: display.clone(), source })
}

impl OnnxModel {
    /// Loads `path`, checking that the graph's tensors are the contract's (names and sizes).
    pub fn load(path: &Path) -> Result<OnnxModel, PolicyError> {
        let display = path.display().to_string();
        let load = |message: String| PolicyError::Load { path: display.clone(), message };
        let contract = read_contract(path)?;
        let mut model = tract_onnx::onnx().model_for_path(path).map_err(|e| load(format!("{e}")))?;
        let mut input_roles = Vec::new();
        for (index, outlet) in model.input_outlets().map_err(|e| load(e.to_string()))?.to_vec().iter().enumerate() {
            let name = model.node(outlet.node).name.clone();
            let (role, spec) = contract
                .inputs
                .iter()
                .find(|(_, s)| s.name == name)
                .ok_or_else(|| load(format!("graph input `{name}` is not in the contract's inputs")))?;
            model
                .set_input_fact(index, f32::fact(&spec.shape).into())
                .map_err(|e| load(format!("input `{name}`: {e}")))?;
            input_roles.push(role.clone());
        }
        if input_roles.len() != contract.inputs.len() {
            return Err(load(format!(
                "graph has {} inputs, the contract {}",
                input_roles.len(),
                contract.inputs.len()
            )));
        }
        let mut output_roles = Vec::new();
        for outlet in model.output_outlets().map_err(|e| load(e.to_string()))?.to_vec() {
            let name =
                model.outlet_label(outlet).map(str::to_string).unwrap_or_else(|| model.node(outlet.node).name.clone());
            let (role, _) = contract
                .outputs
                .iter()
                .find(|(_, s)| s.name == name)
                .ok_or_else(|| load(format!("graph output `{name}` is not in the contract's outputs")))?;
            output_roles.push(role.clone());
        }
        let typed = model.into_optimized().map_err(|e| load(format!("optimizing: {e}")))?;
        for (k, outlet) in typed.output_outlets().map_err(|e| load(e.to_string()))?.iter().enumerate() {
            let fact = typed.outlet_fact(*outlet).map_err(|e| load(e.to_string()))?;
            let want = contract.outputs[&output_roles[k]].len();
            let got = fact.shape.as_concrete().map(|s| s.iter().product::<usize>());
            if got != Some(want) {
                return Err(load(format!(
                    "output `{}` has shape {:?}, the contract {want} values",
                    output_roles[k], fact.shape
                )));
            }
        }
        let plan = typed.into_runnable().map_err(|e| load(format!("planning: {e}")))?;
        let state = plan.spawn().map_err(|e| load(e.to_string()))?;
        Ok(OnnxModel { contract, path: display, input_roles, output_roles, state })
    }

    /// Runs the graph on `inputs` (by role, each of the contract's size); outputs by role.
    pub fn run(&mut self, inputs: &[(&str, &[f32])]) -> Result<BTreeMap<String, Vec<f32>>, PolicyError> {
        let mut values: TVec<TValue> = TVec::new();
        for role in &self.input_roles {
            let spec = &self.contract.inputs[role];
            let data = inputs
                .iter()
                .find(|(r, _)| r == role)
                .map(|(_, d)| *d)
                .ok_or_else(|| PolicyError::Run(format!("input `{role}` not given")))?;
            if data.len() != spec.len() {
                return Err(PolicyError::Run(format!(
                    "input `{role}`: {} values, expected {}",
                    data.len(),
                    spec.len()
                )));
            }
            let tensor = Tensor::from_shape(&spec.shape, data).map_err(|e| PolicyError::Run(e.to_string()))?;
            values.push(tensor.into_tvalue());
        }
        let outputs = self.state.run(values).map_err(|e| PolicyError::Run(e.to_string()))?;
        let mut out = BTreeMap::new();
        for (role, value) in self.output_roles.iter().zip(outputs) {
            let view = value.to_plain_array_view::<f32>().map_err(|e| PolicyError::Run(e.to_string()))?;
            if let Some(bad) = view.iter().find(|v| !v.is_finite()) {
                return Err(PolicyError::Run(format!("output `{role}` holds {bad}")));
            }
            out.insert(role.clone(), view.iter().copied().collect());
        }
        Ok(out)
    }
}
