"""Checks of the test policies in policies/: the policy contract in each model's metadata, the joint
names against urdf/tutu.urdf, the observation layouts against the declared shapes, onnxruntime against
the stored reference outputs, deterministic regeneration, and the tick benchmark script."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "msgs" / "python"))

from abot_msgs_py.profile import RobotProfile

PROFILE = RobotProfile.load()
POLICIES = REPO / "policies"
URDF = REPO / "urdf" / "tutu.urdf"
LOCO = POLICIES / "locomotion_test"
TRACK = POLICIES / "tracking_random"
CONTRACT_KEY = "abot.policy_contract"

KINDS = {
    LOCO / "policy.onnx": "locomotion",
    LOCO / "policy_wrong_joint.onnx": "locomotion",
    TRACK / "vae_encoder.onnx": "tracking_vae_encoder",
    TRACK / "flow_encoder.onnx": "tracking_flow_encoder",
    TRACK / "flow_velocity.onnx": "tracking_flow_velocity",
    TRACK / "residual.onnx": "tracking_residual",
    POLICIES / "lidar_random" / "encoder.onnx": "lidar_memory_encoder",
}
MODELS = list(KINDS)
TRACKING = [p for p in MODELS if p.parent == TRACK]
# What tract-onnx is expected to load: basic operators only (Sin/Cos for the velocity head's time
# embedding).
ALLOWED_OPS = {
    *("MatMul", "Gemm", "Add", "Mul", "Sub", "Div", "Tanh", "Relu", "Elu", "Sigmoid", "Concat"),
    *("Reshape", "Transpose", "Softmax", "ReduceMean", "Sqrt", "Slice", "Split", "Sin", "Cos"),
    *("Conv", "AveragePool"),  # the LiDAR memory encoder's per-frame CNN
}
COMMON_FIELDS = {"format", "kind", "rate_hz", "joint_names", "default_pose", "action_scale", "kp", "kd"}
TOLERANCE = 1e-6


def load(path: Path) -> onnx.ModelProto:
    return onnx.load(str(path))


def contract_of(model: onnx.ModelProto) -> dict:
    props = {p.key: p.value for p in model.metadata_props}
    assert CONTRACT_KEY in props, f"no {CONTRACT_KEY} in the model metadata"
    return json.loads(props[CONTRACT_KEY])


def session(path: Path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def urdf_revolute_joints() -> list[str]:
    root = ET.parse(URDF).getroot()
    return [j.get("name") for j in root.iter("joint") if j.get("type") == "revolute"]


def array(t: dict) -> np.ndarray:
    return np.asarray(t["data"], dtype=np.float32).reshape(t["shape"])


def close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    assert actual.shape == expected.shape, what
    err = float(np.max(np.abs(actual.astype(np.float64) - expected)))
    assert err <= TOLERANCE, f"{what}: max abs error {err:.3g}"


@pytest.mark.parametrize("path", MODELS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_contract_is_present_and_well_formed(path: Path):
    model = load(path)
    assert model.ir_version == 8
    assert [(o.domain, o.version) for o in model.opset_import] == [("", 17)]
    assert {n.op_type for n in model.graph.node} <= ALLOWED_OPS
    c = contract_of(model)
    assert COMMON_FIELDS <= c.keys()
    assert c["format"] == "abot-policy-contract/1"
    assert c["kind"] == KINDS[path]
    # An encoder runs once per LiDAR scan, a policy at the decision rate.
    rate = PROFILE.lidar.rate_hz if c["kind"] == "lidar_memory_encoder" else PROFILE.decision_hz
    assert c["rate_hz"] == rate
    assert c["action_scale"] == 0.25
    assert len(c["joint_names"]) == 12 and len(set(c["joint_names"])) == 12
    assert c["kp"] == [PROFILE.stand_kp] * 12 and c["kd"] == [PROFILE.stand_kd] * 12
    # The profile's nominal pose in the driver's motor order (each leg's joints listed hip, thigh, calf).
    assert c["default_pose"] == PROFILE.pose("nominal", PROFILE.motor_order)
    pose = PROFILE.poses["nominal"]
    for name, q in zip(c["joint_names"], c["default_pose"], strict=True):
        assert pose.get(name.split("_")[1], q) == q, name

    # The declared inputs and outputs are the graph's, with the same static float32 shapes.
    def graph_io(values) -> dict[str, list[int]]:
        for v in values:
            assert v.type.tensor_type.elem_type == onnx.TensorProto.FLOAT, v.name
        return {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim] for v in values}

    declared_in = {v["name"]: v["shape"] for v in c["inputs"].values()}
    declared_out = {v["name"]: v["shape"] for v in c["outputs"].values()}
    assert declared_in == graph_io(model.graph.input)
    assert declared_out == graph_io(model.graph.output)
    for shape in [*declared_in.values(), *declared_out.values()]:
        assert len(shape) >= 2 and shape[0] == 1 and all(d > 0 for d in shape[1:])


@pytest.mark.parametrize("path", MODELS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_joint_names_against_the_urdf(path: Path):
    names = contract_of(load(path))["joint_names"]
    urdf = urdf_revolute_joints()
    assert len(urdf) == 12
    if path.name == "policy_wrong_joint.onnx":
        assert "FR_knee_joint" in names and sorted(names) != sorted(urdf)
        return
    assert sorted(names) == sorted(urdf)
    # The policies use the driver's motor order (FR, FL, RR, RL), not the URDF's, so the runtime has to
    # match joints by name.
    assert names != urdf
    assert names == list(PROFILE.motor_order)


def test_wrong_joint_policy_differs_only_in_the_contract():
    good, wrong = load(LOCO / "policy.onnx"), load(LOCO / "policy_wrong_joint.onnx")
    assert good.graph.SerializeToString() == wrong.graph.SerializeToString()
    c_good, c_wrong = contract_of(good), contract_of(wrong)
    assert c_wrong["joint_names"] == [n.replace("FR_calf", "FR_knee") for n in c_good["joint_names"]]
    c_wrong["joint_names"] = c_good["joint_names"]
    assert c_wrong == c_good


def test_locomotion_observation_adds_up():
    c = contract_of(load(LOCO / "policy.onnx"))
    obs = c["observation"]
    assert obs["history"] == 10 and obs["order"] == "oldest_first"
    assert [t["name"] for t in obs["terms"]] == [
        "base_angular_velocity",
        "projected_gravity",
        "velocity_command",
        "joint_position",
        "joint_velocity",
        "last_action",
    ]
    for term in obs["terms"]:
        assert len(term["scale"]) == term["dim"], term["name"]
    frame = sum(t["dim"] for t in obs["terms"])
    assert frame == 45
    assert c["inputs"]["obs"] == {"name": "obs", "shape": [1, obs["history"] * frame]}
    assert c["outputs"]["action"] == {"name": "action", "shape": [1, 12]}


def test_tracking_contracts_agree_and_add_up():
    contracts = {p.stem: contract_of(load(p)) for p in TRACKING}
    tracking = contracts["vae_encoder"]["tracking"]
    for name, c in contracts.items():
        assert c["tracking"] == tracking, name
        assert c["joint_names"] == contracts["vae_encoder"]["joint_names"], name
    assert (tracking["ode_steps"], tracking["residual_scale"], tracking["residual_clip"]) == (5, 0.2, 0.5)
    proprio = sum(t["dim"] for t in tracking["proprio_terms"])
    reference = sum(t["dim"] for t in tracking["reference_terms"])
    latent = tracking["latent_dim"]
    assert (proprio, reference, latent) == (45, 24, 32)
    assert len(tracking["window_mean"]) == len(tracking["window_std"]) == reference
    assert all(s > 0 for s in tracking["window_std"])

    def shape(name: str, side: str, role: str) -> list[int]:
        return contracts[name][side][role]["shape"]

    assert shape("vae_encoder", "inputs", "window") == [1, tracking["lookahead"] * reference]
    assert shape("vae_encoder", "outputs", "mu") == shape("vae_encoder", "outputs", "logvar") == [1, latent]
    flow_obs = tracking["history"] * proprio + proprio + reference + latent
    assert shape("flow_encoder", "inputs", "obs") == [1, flow_obs] == [1, 551]
    context = shape("flow_encoder", "outputs", "context")
    assert shape("flow_velocity", "inputs", "context") == context
    assert (
        shape("flow_velocity", "inputs", "action") == shape("flow_velocity", "outputs", "velocity") == [1, 12]
    )
    assert shape("flow_velocity", "inputs", "t") == [1, 1]
    assert shape("residual", "inputs", "obs") == [1, proprio + reference] == [1, 69]
    assert shape("residual", "inputs", "flow_action") == shape("residual", "outputs", "delta") == [1, 12]


def reference_cases() -> list[tuple[Path, dict]]:
    cases = []
    for folder in (LOCO, TRACK):
        ref = json.loads((folder / "reference.json").read_text())
        assert ref["format"] == "abot-policy-reference/1"
        for file, entry in ref["models"].items():
            assert len(entry["cases"]) == 8, file
            cases += [(folder / file, case) for case in entry["cases"]]
    return cases


def test_onnxruntime_reproduces_the_reference_outputs():
    sessions: dict[Path, ort.InferenceSession] = {}
    cases = reference_cases()
    # The LiDAR encoder has no reference file (its input is 640 k values): see its own test.
    with_cases = {
        p for p in MODELS if p.name != "policy_wrong_joint.onnx" and p.parent.name != "lidar_random"
    }
    assert {p for p, _ in cases} == with_cases
    for path, case in cases:
        sess = sessions.setdefault(path, session(path))
        names = list(case["outputs"])
        outputs = sess.run(names, {k: array(v) for k, v in case["inputs"].items()})
        for name, actual in zip(names, outputs, strict=True):
            close(actual, array(case["outputs"][name]), f"{path.name} {name}")


def test_the_whole_tracking_tick_reproduces_the_reference():
    ref = json.loads((TRACK / "reference.json").read_text())
    tracking = contract_of(load(TRACK / "residual.onnx"))["tracking"]
    steps, scale, clip = tracking["ode_steps"], tracking["residual_scale"], tracking["residual_clip"]
    vae, encoder, velocity, residual = (
        session(TRACK / f"{n}.onnx") for n in ("vae_encoder", "flow_encoder", "flow_velocity", "residual")
    )
    assert len(ref["tick"]["cases"]) == 3
    for case in ref["tick"]["cases"]:
        i = {k: array(v) for k, v in case["inputs"].items()}
        o = {k: array(v) for k, v in case["outputs"].items()}
        (mu,) = vae.run(["mu"], {"window": i["window"][None]})
        close(mu[0], o["mu"], "mu")
        obs = np.concatenate([i["history"], i["proprio"], i["reference"], mu[0]])[None]
        (context,) = encoder.run(["context"], {"obs": obs})
        close(context[0], o["context"], "context")
        a = i["eps"][None]
        for k in range(steps):
            t = np.array([[(steps - k) / steps]], dtype=np.float32)
            (v,) = velocity.run(["velocity"], {"context": context, "action": a, "t": t})
            a = (a - np.float32(1.0 / steps) * v).astype(np.float32)
            close(a[0], o["a_steps"][k], f"a after step {k}")
        close(a[0], o["a_flow"], "a_flow")
        (delta,) = residual.run(
            ["delta"], {"obs": np.concatenate([i["proprio"], i["reference"]])[None], "flow_action": a}
        )
        close(delta[0], o["delta"], "delta")
        total = a[0] + np.float32(scale) * np.clip(delta[0], np.float32(-clip), np.float32(clip))
        close(total, o["a_total"], "a_total")


def test_reference_files_stay_small():
    total = sum((folder / "reference.json").stat().st_size for folder in (LOCO, TRACK))
    assert total < 1_000_000


def test_the_generator_is_deterministic(tmp_path: Path):
    subprocess.run(
        [sys.executable, str(POLICIES / "make_policies.py"), "--out-dir", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    for path in MODELS:
        regenerated = tmp_path / path.parent.name / path.name
        assert regenerated.read_bytes() == path.read_bytes(), f"{path.name} differs from its regeneration"
    for folder in (LOCO, TRACK):
        assert (tmp_path / folder.name / "reference.json").is_file()


@pytest.mark.parametrize("mode", [[], ["--locomotion"]], ids=["tracking_tick", "locomotion"])
def test_the_tick_benchmark_runs(mode: list[str]):
    out = subprocess.run(
        [sys.executable, str(POLICIES / "ort_tick_bench.py"), "--iterations", "20", *mode],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    result = json.loads(out)
    assert 0 < result["median_us"] <= result["p99_us"]
    assert result["iterations"] == 20


def test_the_lidar_encoder_takes_the_memory_grid_it_declares():
    path = POLICIES / "lidar_random" / "encoder.onnx"
    contract = contract_of(load(path))
    memory = contract["memory"]
    cells = [
        round((hi - lo) / memory["resolution_m"]) for lo, hi in (memory[k] for k in ("z_m", "y_m", "x_m"))
    ]
    assert contract["inputs"]["memory"]["shape"] == [1, memory["frames"], *cells]
    assert contract["inputs"]["scan_age"]["shape"] == [1, memory["frames"]]
    rng = np.random.default_rng(0)
    occupancy = (rng.random((1, memory["frames"], *cells)) < 0.05).astype(np.float32)
    ages = (np.arange(memory["frames"], dtype=np.float32) * 0.1)[None]
    (latent,) = session(path).run(["latent"], {"memory": occupancy, "scan_age": ages})
    assert latent.shape == (1, 64) and np.all(np.isfinite(latent))
    # Another memory gives another latent: the encoder reads its input.
    (other,) = session(path).run(["latent"], {"memory": np.zeros_like(occupancy), "scan_age": ages})
    assert np.abs(latent - other).max() > 1e-3
