//! An ONNX model, with its contract read from the model's own metadata, run by one of two engines:
//! tract (pure Rust, the default) or ONNX Runtime (`ort`, the library loaded at run time, e.g.
//! from the onnxruntime Python wheel, so nothing is downloaded or linked at build time). Inputs and
//! outputs are addressed by the contract's roles and matched to the graph by tensor name; both
//! engines get the same checks.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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

/// The engines' names, as the `engine` parameter gives them.
const TRACT: &str = "tract";
const ONNXRUNTIME: &str = "onnxruntime";

/// Which engine runs a model (a launch-config parameter `engine` of the nodes with policies).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Engine {
    /// tract: pure Rust, no library to install.
    Tract,
    /// ONNX Runtime from this shared library (`libonnxruntime.so`), one thread.
    Onnxruntime { library: PathBuf },
}

impl Engine {
    /// `tract`, or `onnxruntime` with `library` (None: [`find_onnxruntime`]).
    pub fn parse(name: &str, library: Option<&Path>) -> Result<Engine, String> {
        match name {
            TRACT => Ok(Engine::Tract),
            ONNXRUNTIME => {
                let library = match library {
                    Some(path) => path.to_path_buf(),
                    None => find_onnxruntime().ok_or(
                        "engine `onnxruntime`: no libonnxruntime found (ORT_DYLIB_PATH, or the venv's onnxruntime wheel: \
                         tools/setup-python.sh); give its path",
                    )?,
                };
                Ok(Engine::Onnxruntime { library })
            }
            other => Err(format!("unknown engine `{other}` (tract, onnxruntime)")),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Engine::Tract => TRACT,
            Engine::Onnxruntime { .. } => ONNXRUNTIME,
        }
    }
}

/// The ONNX Runtime library to load: `ORT_DYLIB_PATH`, else the one inside the project venv's
/// onnxruntime wheel (`.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*`,
/// looked for from the working directory up).
pub fn find_onnxruntime() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).filter(|p| p.is_file()) {
        return Some(path);
    }
    find_onnxruntime_in(&std::env::current_dir().ok()?)
}

/// The library of the onnxruntime wheel in the venv of `dir` or a folder above it.
pub fn find_onnxruntime_in(dir: &Path) -> Option<PathBuf> {
    dir.ancestors().find_map(|dir| {
        let lib = dir.join(".venv/lib");
        std::fs::read_dir(lib).ok()?.flatten().find_map(|python| {
            let capi = python.path().join("site-packages/onnxruntime/capi");
            let mut found: Vec<PathBuf> = std::fs::read_dir(capi)
                .ok()?
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("libonnxruntime.so")))
                .collect();
            found.sort();
            found.pop()
        })
    })
}

/// The process's ONNX Runtime environment: one per process, from one library.
static ORT_ENVIRONMENT: std::sync::Mutex<Option<(PathBuf, ort::environment::Environment)>> =
    std::sync::Mutex::new(None);

fn ort_environment(library: &Path) -> Result<ort::environment::Environment, String> {
    let mut held = ORT_ENVIRONMENT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((loaded, environment)) = held.as_ref() {
        if loaded != library {
            return Err(format!(
                "ONNX Runtime is already loaded from {} in this process, not {}",
                loaded.display(),
                library.display()
            ));
        }
        return Ok(environment.clone());
    }
    let environment = ort::init_from(library)
        .map_err(|e| format!("loading ONNX Runtime from {}: {e}", library.display()))?
        .with_name("abot")
        .with_telemetry(false)
        .build()
        .map_err(|e| format!("ONNX Runtime environment: {e}"))?;
    *held = Some((library.to_path_buf(), environment.clone()));
    Ok(environment)
}

/// The contract's role and spec of the graph tensor `name`, one of the graph's `what`s (input or
/// output), matched by tensor name: the same rule on either engine.
fn contract_role<'a>(
    specs: &'a BTreeMap<String, crate::TensorSpec>,
    name: &str,
    what: &str,
) -> Result<(&'a String, &'a crate::TensorSpec), String> {
    specs
        .iter()
        .find(|(_, s)| s.name == name)
        .ok_or_else(|| format!("graph {what} `{name}` is not in the contract's {what}s"))
}

/// Every input of the contract must be one of the graph's (each graph input already matched one).
fn check_input_count(matched: usize, contract: &PolicyContract) -> Result<(), String> {
    if matched != contract.inputs.len() {
        return Err(format!("graph has {matched} inputs, the contract {}", contract.inputs.len()));
    }
    Ok(())
}

/// The contract roles and graph names of an ONNX Runtime session's inputs or outputs (`what`), in
/// the graph's order: each must be a tensor of the contract's, by name, of its size where the
/// graph's shape is static.
fn ort_outlets(
    outlets: &[ort::value::Outlet],
    specs: &BTreeMap<String, crate::TensorSpec>,
    what: &str,
) -> Result<(Vec<String>, Vec<String>), String> {
    let size = |dtype: &ort::value::ValueType| match dtype {
        ort::value::ValueType::Tensor { shape, .. } => {
            shape.iter().all(|d| *d > 0).then(|| shape.iter().product::<i64>() as usize)
        }
        _ => None,
    };
    let (mut roles, mut names) = (Vec::new(), Vec::new());
    for outlet in outlets {
        let name = outlet.name().to_string();
        let (role, spec) = contract_role(specs, &name, what)?;
        if size(outlet.dtype()).is_some_and(|n| n != spec.len()) {
            return Err(format!("{what} `{name}`: the graph's shape is not the contract's {:?}", spec.shape));
        }
        roles.push(role.clone());
        names.push(name);
    }
    Ok((roles, names))
}

/// What runs the graph.
enum Runner {
    Tract(Box<TypedSimpleState>),
    /// The session, and the graph's input and output names in its order.
    Ort {
        session: Box<ort::session::Session>,
        inputs: Vec<String>,
        outputs: Vec<String>,
    },
}

/// A loaded model, ready to run.
pub struct OnnxModel {
    pub contract: PolicyContract,
    pub path: String,
    /// Contract input roles in the graph's input order.
    input_roles: Vec<String>,
    /// Contract output roles in the graph's output order.
    output_roles: Vec<String>,
    runner: Runner,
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
    /// Loads `path` for tract (see [`Self::load_with`]).
    pub fn load(path: &Path) -> Result<OnnxModel, PolicyError> {
        Self::load_with(path, &Engine::Tract)
    }

    /// Loads `path` for `engine`, checking that the graph's tensors are the contract's (names and
    /// sizes).
    pub fn load_with(path: &Path, engine: &Engine) -> Result<OnnxModel, PolicyError> {
        match engine {
            Engine::Tract => Self::load_tract(path),
            Engine::Onnxruntime { library } => Self::load_ort(path, library),
        }
    }

    /// The engine that runs this model.
    pub fn engine(&self) -> &'static str {
        match self.runner {
            Runner::Tract(_) => TRACT,
            Runner::Ort { .. } => ONNXRUNTIME,
        }
    }

    fn load_ort(path: &Path, library: &Path) -> Result<OnnxModel, PolicyError> {
        let display = path.display().to_string();
        let load = |message: String| PolicyError::Load { path: display.clone(), message };
        let contract = read_contract(path)?;
        let environment = ort_environment(library).map_err(load)?;
        let session = ort::session::Session::builder(&environment)
            .and_then(|b| b.with_intra_threads(1).map_err(Into::into))
            .and_then(|b| b.with_inter_threads(1).map_err(Into::into))
            .and_then(|mut b| b.commit_from_file(path))
            .map_err(|e| load(format!("ONNX Runtime: {e}")))?;
        // The graph's tensors must be the contract's, by name, with the contract's sizes.
        let (input_roles, inputs) = ort_outlets(session.inputs(), &contract.inputs, "input").map_err(load)?;
        check_input_count(input_roles.len(), &contract).map_err(load)?;
        let (output_roles, outputs) = ort_outlets(session.outputs(), &contract.outputs, "output").map_err(load)?;
        let runner = Runner::Ort { session: Box::new(session), inputs, outputs };
        Ok(OnnxModel { contract, path: display, input_roles, output_roles, runner })
    }

    fn load_tract(path: &Path) -> Result<OnnxModel, PolicyError> {
        let display = path.display().to_string();
        let load = |message: String| PolicyError::Load { path: display.clone(), message };
        let contract = read_contract(path)?;
        let mut model = tract_onnx::onnx().model_for_path(path).map_err(|e| load(format!("{e}")))?;
        let mut input_roles = Vec::new();
        for (index, outlet) in model.input_outlets().map_err(|e| load(e.to_string()))?.to_vec().iter().enumerate() {
            let name = model.node(outlet.node).name.clone();
            let (role, spec) = contract_role(&contract.inputs, &name, "input").map_err(load)?;
            model
                .set_input_fact(index, f32::fact(&spec.shape).into())
                .map_err(|e| load(format!("input `{name}`: {e}")))?;
            input_roles.push(role.clone());
        }
        check_input_count(input_roles.len(), &contract).map_err(load)?;
        let mut output_roles = Vec::new();
        for outlet in model.output_outlets().map_err(|e| load(e.to_string()))?.to_vec() {
            let name =
                model.outlet_label(outlet).map(str::to_string).unwrap_or_else(|| model.node(outlet.node).name.clone());
            let (role, _) = contract_role(&contract.outputs, &name, "output").map_err(load)?;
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
        Ok(OnnxModel { contract, path: display, input_roles, output_roles, runner: Runner::Tract(Box::new(state)) })
    }

    /// Runs the graph on `inputs` (by role, each of the contract's size); outputs by role.
    pub fn run(&mut self, inputs: &[(&str, &[f32])]) -> Result<BTreeMap<String, Vec<f32>>, PolicyError> {
        let mut given = Vec::with_capacity(self.input_roles.len());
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
            given.push(data);
        }
        let outputs: Vec<Vec<f32>> = match &mut self.runner {
            Runner::Tract(state) => {
                let mut values: TVec<TValue> = TVec::new();
                for (role, data) in self.input_roles.iter().zip(&given) {
                    let shape = &self.contract.inputs[role].shape;
                    let tensor = Tensor::from_shape(shape, data).map_err(|e| PolicyError::Run(e.to_string()))?;
                    values.push(tensor.into_tvalue());
                }
                let outputs = state.run(values).map_err(|e| PolicyError::Run(e.to_string()))?;
                outputs
                    .iter()
                    .map(|v| {
                        let view = v.to_plain_array_view::<f32>().map_err(|e| PolicyError::Run(e.to_string()))?;
                        Ok(view.iter().copied().collect())
                    })
                    .collect::<Result<_, PolicyError>>()?
            }
            Runner::Ort { session, inputs, outputs } => {
                let mut values = Vec::with_capacity(inputs.len());
                for ((name, role), data) in inputs.iter().zip(&self.input_roles).zip(&given) {
                    let shape: Vec<i64> = self.contract.inputs[role].shape.iter().map(|d| *d as i64).collect();
                    let tensor = ort::value::Tensor::from_array((shape, data.to_vec()))
                        .map_err(|e| PolicyError::Run(format!("input `{role}`: {e}")))?;
                    values.push((std::borrow::Cow::from(name.as_str()), ort::session::SessionInputValue::from(tensor)));
                }
                let results = session.run(values).map_err(|e| PolicyError::Run(format!("ONNX Runtime: {e}")))?;
                outputs
                    .iter()
                    .map(|name| {
                        let (_, data) = results[name.as_str()]
                            .try_extract_tensor::<f32>()
                            .map_err(|e| PolicyError::Run(format!("output `{name}`: {e}")))?;
                        Ok(data.to_vec())
                    })
                    .collect::<Result<_, PolicyError>>()?
            }
        };
        let mut out = BTreeMap::new();
        for (role, values) in self.output_roles.iter().zip(outputs) {
            let want = self.contract.outputs[role].len();
            if values.len() != want {
                return Err(PolicyError::Run(format!("output `{role}`: {} values, the contract {want}", values.len())));
            }
            if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
                return Err(PolicyError::Run(format!("output `{role}` holds {bad}")));
            }
            out.insert(role.clone(), values);
        }
        Ok(out)
    }
}
