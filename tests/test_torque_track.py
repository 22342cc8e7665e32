"""The torque track: the rl_torque scenario under the PettingZoo/Gymnasium checkers, the residual in
torque mode (a zero correction is NN/RISE bit for bit, numpy vs numba), and the shipped torque-track
model folders (weights only, the right shapes on rl_torque, refused elsewhere)."""

import os
import sys
import warnings

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.envs import vector
from rise_formation_env.learning.residual import ResidualPolicy, ResidualSpec, zero_correction
from conftest import assert_same_evaluation, residual_learner_and_reference

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from baselines import torque_track  # noqa: E402

REF = ("nn_rise", "stabilised_high_gain")
BOUND = torque_track.RESIDUAL_BOUND_NM


def test_rl_torque_is_scenario_one_with_torque_agents_at_5_ms():
    c = rfe.load_scenario("rl_torque")
    p = rfe.load_scenario("paper_scenario1")
    assert c.action.mode == "torque" and c.action.normalize is True
    assert c.sim.dt * c.sim.physics_steps_per_action == pytest.approx(torque_track.CONTROL_PERIOD_S)
    assert c.sim.dt * c.sim.physics_steps_per_action * c.sim.max_cycles == pytest.approx(40.0)
    assert list(c.controlled) == ["F1", "F2", "F3", "F4", "F5"]
    # noise, disturbances, friction, formation and reference as Scenario I
    assert (c.effects, c.formation, c.reference, c.init) == (p.effects, p.formation, p.reference, p.init)
    env = rfe.parallel_env("rl_torque")
    assert env.possible_agents == ["F1", "F2", "F3", "F4", "F5"]
    assert env.dt_control == pytest.approx(0.005)
    for a in env.possible_agents:
        np.testing.assert_array_equal(env.action_space(a).high, [1.0, 1.0])
    np.testing.assert_array_equal(env.action_map.high, [c.robot.tau_max] * 2)


def test_rl_torque_passes_the_pettingzoo_and_gymnasium_checkers():
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        parallel_api_test(rfe.parallel_env("rl_torque", max_cycles=40), num_cycles=40)
    assert not [str(w.message) for w in rec], [str(w.message) for w in rec]
    parallel_seed_test(lambda: rfe.parallel_env("rl_torque", max_cycles=50), num_cycles=50)
    env = vector.make_single_agent_env("rl_torque", agent="F3", max_cycles=30)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert not [m for m in map(str, (w.message for w in rec)) if "normaliz" in m.lower() or "symmetric" in m.lower()]


def test_zero_torque_residual_equals_nn_rise_bit_for_bit():
    kw = dict(seeds=[3, 4], max_cycles=300)
    a = rfe.evaluate(REF[0], "rl_torque", variant=REF[1], **kw)
    for batched in (True, False):
        b = rfe.evaluate(torque_track.zero_residual, "rl_torque", batched=batched, **kw)
        assert b.controller == "residual"
        assert_same_evaluation(a, b)


def test_zero_torque_residual_in_the_training_env_steps_the_reference():
    """learner_vec_env on rl_torque with a = 0 sends exactly the reference torques; with a = ±1
    the torques move by exactly the bound (N m) before the clip to tau_max."""
    pytest.importorskip("stable_baselines3")
    E, T = 2, 20
    env, x, venv, ref, obs = residual_learner_and_reference("rl_torque", REF, BOUND, E, T, seed=7)
    K = venv.n_agents
    for _ in range(2 * T + 3):  # across two auto-resets
        np.testing.assert_array_equal(x[:, :obs.shape[-1]], obs.reshape(E * K, -1))
        act = ref.act_batch(obs)
        # the learner also sees the reference torques / tau_max
        np.testing.assert_allclose(x[:, obs.shape[-1]:], np.clip(act.reshape(E * K, 2), -1, 1), rtol=1e-6)
        x, rew, dones, _ = env.step(np.zeros((E * K, 2), np.float32))
        obs, r, te, tr, _ = venv.step(act)
        np.testing.assert_array_equal(rew, r.reshape(-1).astype(np.float32))
        done = (te | tr).any(axis=1)
        if done.any():
            ref.reset_batch(done, [None] * int(done.sum()))
    pol = ResidualPolicy(controllers.make(REF[0], venv, variant=REF[1], physical_actions=True),
                         lambda o, u: np.ones((len(o), 2)), BOUND, venv.action_map.high)
    u_ref = np.array([[10.0, -20.0], [290.0, -299.0]], np.float32)
    np.testing.assert_allclose(pol.compose(u_ref, np.array([[1.0, -1.0], [1.0, 1.0]])),
                               [[60.0, -70.0], [300.0, -249.0]], rtol=1e-6)


def test_torque_residual_numpy_and_numba_agree():
    """The reference inside the residual on its compiled control sample (numba) and on the numpy laws
    give the same torque trajectory to rounding, with a non-zero (state-dependent) correction."""
    pytest.importorskip("numba")

    def correction(raw, u_ref):
        return np.tanh(np.stack([raw[:, 0] - 2.0, raw[:, 1] - raw[:, 3]], axis=-1) * 5.0)

    def factory(backend):
        def make(env):
            ref = controllers.make(REF[0], env, variant=REF[1], physical_actions=True, backend=backend)
            return ResidualPolicy(ref, correction, BOUND, env.action_map.high, action_map=env.action_map)
        return make

    kw = dict(seeds=[5], max_cycles=400)
    a = rfe.evaluate(factory("numba"), "rl_torque", **kw)
    b = rfe.evaluate(factory("numpy"), "rl_torque", **kw)
    assert a.diverged["count"] == 0 and b.diverged["count"] == 0
    for ha, hb in zip(a.histories, b.histories):
        np.testing.assert_allclose(ha.separation_error, hb.separation_error, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ha.bearing_error, hb.bearing_error, rtol=0, atol=1e-9)


def test_residual_bound_wider_than_the_action_box_is_refused():
    venv = vector.make("rl_torque", num_envs=1, max_cycles=5)
    ref = controllers.make(REF[0], venv, variant=REF[1], physical_actions=True)
    with pytest.raises(ValueError, match=r"bound.*300"):
        ResidualPolicy(ref, zero_correction, (400.0, 50.0), venv.action_map.high)


def test_track_rows_name_existing_controllers_and_folders():
    avail = controllers.available()
    names = [r["name"] for r in torque_track.ROWS]
    assert len(names) == len(set(names)) and torque_track.REFERENCE in names
    for row in torque_track.ROWS:
        if row["kind"] == "analytic":
            assert row["variant"] in avail[row["controller"]]
        if row["kind"] == "learned":
            assert os.path.isfile(os.path.join(ROOT, row["model"], "meta.json")), row["model"]
            assert os.path.isfile(os.path.join(ROOT, row["train_config"])), row["train_config"]
    assert set(torque_track.TARGETS) == {label for label, *_ in torque_track.MODELS}
    assert {against for _, _, against in torque_track.TARGETS.values()} <= set(names)
    assert torque_track.TUNED_PARAMS and set(torque_track.TUNED_PARAMS) <= set(controllers.validate_controller(
        "nn_rise", "stabilised_high_gain", torque_track.TUNED_PARAMS))


@pytest.mark.parametrize("label", [m[0] for m in torque_track.MODELS])
def test_shipped_torque_model_loads_safely_and_acts_on_rl_torque(label):
    pytest.importorskip("torch")
    pytest.importorskip("safetensors")
    from rise_formation_env.learning.model_folders import (ModelMismatchError, load_policy, pickled_files,
                                                           read_meta)

    folder = torque_track.model_folder(label)
    meta = read_meta(folder)
    assert meta.scenario == "rl_torque" and meta.action_mode == "torque"
    assert not pickled_files(folder, meta)  # weights only: nothing to unpickle
    assert 0 < meta.train_wall_time_s <= 30 * 60
    assert meta.command.startswith("python baselines/")
    factory = load_policy(folder)  # trust_model=False
    venv = vector.make("rl_torque", num_envs=2, max_cycles=20)
    obs, _ = venv.reset(seed=11)
    pol = factory(venv)
    pol.reset_batch(np.ones(2, bool), None, num_envs=2)
    for _ in range(5):
        act = np.asarray(pol.act_batch(obs))
        assert act.shape == (2, 5, 2) and np.all(np.isfinite(act)) and np.all(np.abs(act) <= 1.0)
        obs, *_ = venv.step(act)
    # the PettingZoo face, per agent
    env = rfe.parallel_env("rl_torque", max_cycles=10)
    o, _ = env.reset(seed=12)
    p = factory(env)
    p.reset(seed=12)
    a = p.act(o)
    assert set(a) == set(env.agents) and all(np.shape(v) == (2,) for v in a.values())
    # a velocity-mode scenario is refused, the mismatch named
    with pytest.raises(ModelMismatchError, match="action mode"):
        factory(vector.make("rl_followers", num_envs=1, max_cycles=5))


def test_residual_spec_params_reach_the_reference_and_are_checked():
    spec = ResidualSpec.from_dict({"controller": "nn_rise", "variant": "stabilised_high_gain",
                                   "bound": [50.0, 50.0], "params": {"k_s": 60.0}})
    assert spec.to_dict()["params"] == {"k_s": 60.0}
    assert "params" not in ResidualSpec(*REF, BOUND).to_dict()  # older folders' meta unchanged
    venv = vector.make("rl_torque", num_envs=1, max_cycles=5)
    assert np.all(spec.make_reference(venv).k_s == 60.0)
    with pytest.raises(ValueError, match=r"residual.params: .*k_z"):
        ResidualSpec(*REF, BOUND, params={"k_z": 1.0})


def test_zero_residual_on_the_tuned_reference_equals_the_tuned_law():
    """A residual whose spec carries the tuned gains (``residual.params``) is, with a zero correction,
    the tuned NN/RISE bit for bit (and differs from the paper-gain one)."""
    spec = ResidualSpec(*REF, BOUND, params=torque_track.TUNED_PARAMS)

    def factory(env):
        return ResidualPolicy(spec.make_reference(env), zero_correction, spec.bound, env.action_map.high,
                              action_map=env.action_map)

    kw = dict(seeds=[2], max_cycles=300)
    a = rfe.evaluate(REF[0], "rl_torque", variant=REF[1], params=torque_track.TUNED_PARAMS, **kw)
    b = rfe.evaluate(factory, "rl_torque", **kw)
    c = rfe.evaluate(REF[0], "rl_torque", variant=REF[1], **kw)
    np.testing.assert_array_equal(a.histories[0].separation_error, b.histories[0].separation_error)
    assert not np.array_equal(a.histories[0].separation_error, c.histories[0].separation_error)
