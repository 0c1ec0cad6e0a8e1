"""The flow-matching tracker the project trains (policies/train/flow.py, tracking.py): the network
the trainer differentiates is the graph the runtime runs, the shipped student loads under its
contract and says how it was trained, and the tracker's bindings give training the node's own
inputs. Needs the bindings (tools/build-bindings.sh), not the training framework: `flow.py`'s
forward pass is numpy here and JAX in the trainer, one code.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import onnx

from graph_clients import ROOT

sys.path[:0] = [str(ROOT / "policies")]

from train import env, flow, tracking_env  # noqa: E402

STUDENT = ROOT / "policies" / "tracking_student"


def _contract(path: Path) -> dict:
    return json.loads({p.key: p.value for p in onnx.load(str(path)).metadata_props}[flow.mp.CONTRACT_KEY])


def _tick(folder: Path, obs: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One tick on onnxruntime as the runtime composes it (make_policies.flow_tick, the fixture's
    reference tick), from a raw observation row: the window normalised with the contract's
    statistics."""
    sessions = {k: flow.mp.session(onnx.load(str(folder / f))) for k, f in flow.FILES.items()}
    t = _contract(folder / flow.FILES["flow_encoder"])["tracking"]
    window, history, proprio, reference = (x[0] for x in flow.split(obs))
    lookahead = t["lookahead"]
    window = (window - np.tile(t["window_mean"], lookahead)) / np.tile(t["window_std"], lookahead)
    window = window.astype(np.float32)
    out = flow.mp.flow_tick(sessions, window, history.reshape(-1), proprio, reference, noise[0])
    return out["a_flow"][None], out["a_total"][None]


def test_the_trainers_network_is_the_exported_graph_normalisation_folded_in(tmp_path: Path):
    rng = np.random.default_rng(3)
    params = {
        k: v + 0.05 * rng.standard_normal(v.shape).astype(np.float32) for k, v in flow.init(rng).items()
    }
    data = (2.0 * rng.standard_normal((64, flow.OBS)) + 0.5).astype(np.float32)
    stats = flow.statistics(data)
    flow.export(params, stats, tmp_path, {"test": True})
    obs = data[:1]
    noise = rng.standard_normal((1, flow.ACTIONS)).astype(np.float32)
    want_flow, want_total = flow.act(np, params, flow.normalise(np, stats, obs), noise)
    got_flow, got_total = _tick(tmp_path, obs, noise)
    assert np.abs(got_flow - want_flow).max() < 1e-4 * (1.0 + np.abs(want_flow).max())
    assert np.abs(got_total - want_total).max() < 1e-4 * (1.0 + np.abs(want_total).max())
    assert flow.load_training(tmp_path) == {"test": True}


def test_the_shipped_student_loads_under_its_contract_and_says_how_it_was_trained():
    contracts = {k: _contract(STUDENT / f) for k, f in flow.FILES.items()}
    first = contracts["flow_encoder"]
    for kind, c in contracts.items():
        assert c["kind"] == f"tracking_{kind}"
        assert c["joint_names"] == first["joint_names"] and c["tracking"] == first["tracking"]
        doc = onnx.load(str(STUDENT / flow.FILES[kind])).doc_string
        assert "RANDOM" not in doc and "distilled" in doc, doc
    # The window statistics are the data's, not the fixture's placeholders.
    assert first["tracking"]["window_std"] != [0.3] * 12 + [2.0] * 12
    training = flow.load_training(STUDENT)
    assert training["teacher"].startswith("reference backend") and training["samples"] > 10_000
    card = (STUDENT / "README.md").read_text()
    assert "abot eval tracking --backend flow" in card


def test_the_trackers_bindings_give_the_flow_backends_inputs_and_targets_for_every_joint():
    overrides = json.dumps({"backend": "flow", "policy": str(STUDENT)})
    student = env.abot_py.Tracker(tracking_env.LAUNCH, overrides=overrides)
    teacher = env.abot_py.Tracker(tracking_env.LAUNCH)
    assert "bow" in dict(student.clips)
    sim = env.Sim(env.SimConfig())
    sim.place("nominal")
    bridge = env.abot_py.Bridge(tracking_env.LAUNCH)
    _, relay = bridge.tick(0, sim.lowstate().serialize())
    for tracker in (student, teacher):
        tracker.lowstate(relay, 0)
        tracker.behavior(tracking_env.behavior_state(True, 0.0))
        tracker.play("bow", 0)
    targets = [env.JointTargets.deserialize(t.step(0)) for t in (student, teacher)]
    assert all(len(t.q) == 12 and t.joint_names == bridge.joint_names for t in targets)
    assert all(np.isfinite(t.q).all() for t in targets)
    assert teacher.flow_inputs() is None
    window, history, proprio, reference = student.flow_inputs()
    assert (len(window), len(history), len(proprio), len(reference)) == (480, 450, 45, 24)
    # Standing at the clip's first frame: the history is the current block repeated (a cold start).
    assert history == proprio * 10
    try:
        student.play("moonwalk", 0)
    except ValueError as e:
        assert "unknown clip `moonwalk`" in str(e)
    else:
        raise AssertionError("an unknown clip was accepted")
