//! The models in `policies/` against the robot and against Python onnxruntime: contracts checked
//! at load (refusals name the field), outputs equal to onnxruntime's recorded outputs.

use std::path::{Path, PathBuf};

use abot_policy::{read_contract, ContractError, OnnxModel, PolicyContract, PolicyError};
use abot_robot::RobotModel;
use serde_json::Value;

fn policies() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies")
}

fn robot() -> RobotModel {
    RobotModel::tutu()
}

const MODELS: [&str; 5] = [
    "locomotion_test/policy.onnx",
    "tracking_random/vae_encoder.onnx",
    "tracking_random/flow_encoder.onnx",
    "tracking_random/flow_velocity.onnx",
    "tracking_random/residual.onnx",
];

#[test]
fn every_shipped_model_loads_and_its_contract_fits_the_robot() {
    for file in MODELS {
        let model = OnnxModel::load(&policies().join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        let mapping = model.contract.validate(&robot()).unwrap_or_else(|e| panic!("{file}: {e}"));
        // The policies list joints in the Unitree order: matched by name, not by position.
        let robot = robot();
        let names: Vec<&str> = mapping.to_urdf.iter().map(|&j| robot.joint_names()[j].as_str()).collect();
        assert_eq!(names[0], "FR_hip_joint", "{file}");
        assert_eq!(names, model.contract.joint_names, "{file}");
    }
}

#[test]
fn a_model_for_another_joint_set_refuses_to_start_naming_the_field() {
    let contract = read_contract(&policies().join("locomotion_test/policy_wrong_joint.onnx")).unwrap();
    let error = contract.validate(&robot()).unwrap_err();
    assert_eq!(
        error,
        ContractError::Field { field: "joint_names".into(), message: "`FR_knee_joint` is not a joint of tutu".into() },
        "{error}"
    );
}

#[test]
fn a_file_without_a_contract_is_refused() {
    let dir = std::env::temp_dir().join(format!("abot-policy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("junk.onnx");
    std::fs::write(&junk, b"not a model").unwrap();
    assert!(matches!(OnnxModel::load(&junk), Err(PolicyError::Load { .. })));
}

/// The locomotion contract with one field changed by `edit`, and the field its refusal must name.
#[test]
fn every_contract_mismatch_is_refused_naming_its_field() {
    let original = read_contract(&policies().join("locomotion_test/policy.onnx")).unwrap();
    original.validate(&robot()).unwrap();
    type Edit = fn(&mut PolicyContract);
    let cases: [(&str, Edit); 12] = [
        ("format", |c| c.format = "abot-policy-contract/0".into()),
        ("rate_hz", |c| c.rate_hz = f64::NAN),
        ("joint_names", |c| c.joint_names.pop().map(|_| ()).unwrap()),
        ("joint_names", |c| c.joint_names[1] = c.joint_names[0].clone()),
        ("default_pose", |c| c.default_pose[2] = 0.5),
        ("default_pose", |c| c.default_pose.truncate(11)),
        ("action_scale", |c| c.action_scale = 0.0),
        ("kp", |c| c.kp[0] = 900.0),
        ("kd", |c| c.kd[3] = -1.0),
        ("observation.terms[2].name", |c| c.observation.as_mut().unwrap().terms[2].name = "lidar".into()),
        ("observation.terms[3].scale", |c| c.observation.as_mut().unwrap().terms[3].scale = Some(vec![1.0])),
        ("inputs.obs.shape", |c| c.observation.as_mut().unwrap().history = 5),
    ];
    for (name, edit) in cases {
        let mut contract = original.clone();
        edit(&mut contract);
        match contract.validate(&robot()) {
            Err(ContractError::Field { field, message }) => assert_eq!(field, name, "{message}"),
            other => panic!("{name}: {other:?}"),
        }
    }
}

fn tensor(value: &Value) -> Vec<f32> {
    value["data"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect()
}

fn reference(folder: &str) -> Value {
    let text = std::fs::read_to_string(policies().join(folder).join("reference.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// Largest |a − b| over matching outputs.
fn worst_difference(model: &mut OnnxModel, case: &Value) -> f64 {
    let inputs: Vec<(String, Vec<f32>)> =
        case["inputs"].as_object().unwrap().iter().map(|(k, v)| (k.clone(), tensor(v))).collect();
    let roles: Vec<String> = inputs
        .iter()
        .map(|(name, _)| model.contract.inputs.iter().find(|(_, s)| &s.name == name).unwrap().0.clone())
        .collect();
    let by_role: Vec<(&str, &[f32])> =
        roles.iter().zip(&inputs).map(|(r, (_, d))| (r.as_str(), d.as_slice())).collect();
    let outputs = model.run(&by_role).unwrap();
    let mut worst: f64 = 0.0;
    for (name, expected) in case["outputs"].as_object().unwrap() {
        let role = model.contract.outputs.iter().find(|(_, s)| &s.name == name).unwrap().0;
        for (a, b) in outputs[role].iter().zip(tensor(expected)) {
            worst = worst.max((f64::from(*a) - f64::from(b)).abs());
        }
    }
    worst
}

#[test]
fn outputs_equal_python_onnxruntime_within_1e_5() {
    for (folder, file) in MODELS.map(|m| m.split_once('/').unwrap()) {
        let reference = reference(folder);
        let cases = reference["models"][file]["cases"].as_array().unwrap();
        let mut model = OnnxModel::load(&policies().join(folder).join(file)).unwrap();
        let worst = cases.iter().map(|c| worst_difference(&mut model, c)).fold(0.0, f64::max);
        println!("{folder}/{file}: {} cases, largest difference from onnxruntime {worst:.2e}", cases.len());
        assert!(worst < 1e-5, "{file}: {worst}");
    }
}

fn onnxruntime() -> abot_policy::Engine {
    let library = abot_policy::find_onnxruntime_in(&policies())
        .expect("libonnxruntime of the venv's onnxruntime wheel (tools/setup-python.sh)");
    abot_policy::Engine::Onnxruntime { library }
}

#[test]
fn onnx_runtime_as_the_engine_gives_the_recorded_onnxruntime_outputs_and_tracts_within_1e_5() {
    let engine = onnxruntime();
    for (folder, file) in MODELS.map(|m| m.split_once('/').unwrap()) {
        let path = policies().join(folder).join(file);
        let reference = reference(folder);
        let cases = reference["models"][file]["cases"].as_array().unwrap();
        let mut ort = OnnxModel::load_with(&path, &engine).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(ort.engine(), "onnxruntime");
        let worst = cases.iter().map(|c| worst_difference(&mut ort, c)).fold(0.0, f64::max);
        // Engine against engine on the same inputs (the cases' own).
        let mut tract = OnnxModel::load(&path).unwrap();
        let mut apart = 0.0f64;
        for case in cases {
            let inputs: Vec<(String, Vec<f32>)> = case["inputs"]
                .as_object()
                .unwrap()
                .iter()
                .map(|(name, v)| {
                    let role = tract.contract.inputs.iter().find(|(_, s)| &s.name == name).unwrap().0.clone();
                    (role, tensor(v))
                })
                .collect();
            let given: Vec<(&str, &[f32])> = inputs.iter().map(|(r, v)| (r.as_str(), v.as_slice())).collect();
            let (a, b) = (tract.run(&given).unwrap(), ort.run(&given).unwrap());
            for (role, values) in &a {
                for (x, y) in values.iter().zip(&b[role]) {
                    apart = apart.max((f64::from(*x) - f64::from(*y)).abs());
                }
            }
        }
        println!("{folder}/{file}: onnxruntime engine {worst:.2e} from the recorded outputs, {apart:.2e} from tract");
        assert!(worst < 1e-5 && apart < 1e-5, "{file}: {worst} {apart}");
    }
    // The same refusals: a file without a contract.
    let dir = std::env::temp_dir().join(format!("abot-policy-ort-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("junk.onnx"), b"not a model").unwrap();
    assert!(matches!(OnnxModel::load_with(&dir.join("junk.onnx"), &engine), Err(PolicyError::Load { .. })));
    assert!(abot_policy::Engine::parse("tensorrt", None).unwrap_err().contains("unknown engine"));
}
