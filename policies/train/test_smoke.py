"""The training smoke test (needs the training setup, tools/setup-training.sh; not run in CI):

    .venv/bin/python -m pytest -q policies/train

A few seconds on tiny data: the teacher's rollout gives observations and labels, the loss falls,
and the exported student loads under its contract in the runtime (tract, through the bindings) and
produces targets for every joint.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import env, locomotion, student


def test_a_few_steps_of_training_lower_the_loss_and_the_export_runs_in_the_runtime(tmp_path: Path):
    rng = np.random.default_rng(0)
    params = student.init(rng)
    first = tmp_path / "init.onnx"
    student.export(params, first)
    contract = student.load_contract(first)
    ep = env.rollout(first, contract, seed=1, seconds=3.0, beta=1.0, randomization=env.Randomization.none())
    x, y = np.array(ep.obs), np.array(ep.actions)
    assert x.shape == (len(ep.obs), student.OBS) and y.shape == (len(x), student.ACTIONS) and len(x) > 100
    params["mean"], params["std"] = x.mean(0), np.maximum(x.std(0), 1e-2)
    plan = locomotion.Plan(steps=200, batch=128, learning_rate=1e-3)
    params, losses = locomotion.train(params, x, y, plan, rng)
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:20]), "the loss did not fall"
    exported = tmp_path / "student.onnx"
    student.export(params, exported, {"smoke": True})
    # The runtime's numbers are the network's (float32 in tract beside numpy's).
    overrides = json.dumps({"backend": "onnx", "policy": str(exported)})
    runner = env.abot_py.Runner(env.LAUNCH, overrides=overrides)
    assert student.load_training(exported) == {"smoke": True}
    sim = env.Sim(env.SimConfig())
    bridge = env.abot_py.Bridge(env.LAUNCH)
    _, relay = bridge.tick(0, sim.lowstate().serialize())
    runner.lowstate(relay, 0)
    targets = runner.step(0)
    assert targets is not None, runner.last_error
    assert len(env.JointTargets.deserialize(targets).q) == student.ACTIONS
    obs = np.asarray(runner.observation(), np.float32)
    action = student.forward(params, obs[None])[0]
    q = np.asarray(env.JointTargets.deserialize(targets).q)
    names = bridge.joint_names
    policy_q = np.array([q[names.index(n)] for n in contract["joint_names"]])
    want = np.asarray(contract["default_pose"]) + contract["action_scale"] * action
    assert np.allclose(policy_q, want, atol=1e-5)


def test_the_tracker_trains_end_to_end_on_tiny_data_and_its_export_runs_in_the_runtime(tmp_path: Path):
    """Two rounds on two library clips and two generated ones (tracking.py --smoke): the data
    engine keeps clips, the losses are finite, and the four exported graphs drive the `flow`
    backend of the runtime's tracker core to targets for every joint."""
    from . import flow, tracking, tracking_env

    assert tracking.main(["--smoke", "--out", str(tmp_path), "--workers", "1"]) == 0
    rows = json.loads((tmp_path / "train" / "metrics.json").read_text())
    assert len(rows) == 2 and all(np.isfinite(r["loss_flow"]) for r in rows)
    assert flow.load_training(tmp_path)["generated"]["kept"] >= 1
    overrides = json.dumps({"backend": "flow", "policy": str(tmp_path)})
    tracker = env.abot_py.Tracker(tracking_env.LAUNCH, overrides=overrides)
    sim = env.Sim(env.SimConfig())
    bridge = env.abot_py.Bridge(tracking_env.LAUNCH)
    _, relay = bridge.tick(0, sim.lowstate().serialize())
    tracker.lowstate(relay, 0)
    targets = tracker.step(0)
    assert targets is not None, tracker.last_error
    assert np.isfinite(env.JointTargets.deserialize(targets).q).all()


def test_table5s_shove_and_load_reach_the_rollout():
    """`table5` runs the evaluation's situation in the training rollouts: with its 40 N shove the
    teacher's robot tilts further than on the same walk without it, and the payload is on the
    model."""
    from . import table5

    contract = student.load_contract(table5.SHIPPED_POLICY)
    seconds = table5.WALK_S + table5.PUSH_AFTER_S + 1.0
    tilts = []
    for push_after in (table5.PUSH_AFTER_S, 100.0):
        ep = env.rollout(
            table5.SHIPPED_POLICY,
            contract,
            0,
            seconds,
            1.0,
            env.Randomization.none(),
            [(table5.WALK_S, np.array([0.3, 0.0, 0.0]))],
            intervene=False,
            sim_config=table5.scenario(4.0, 0.05, push_after),
        )
        assert not ep.fell
        tilts.append(ep.max_tilt_rad)
    assert tilts[0] > tilts[1] + np.radians(3.0), f"worst tilt {np.degrees(tilts)} deg, shoved and not"
    loaded = env.Sim(table5.scenario(4.0, 0.0))
    assert loaded.model.body_mass.sum() - env.Sim(env.SimConfig()).model.body_mass.sum() > 3.9
