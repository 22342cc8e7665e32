"""The torque inner loop of velocity mode (``action.inner_loop``, rise_formation_env.sim.tracking_laws).

* ``pi`` (the default) is today's PI loop: a scenario that names it runs the trajectory of one that
  does not, bit for bit, on both backends;
* a bad inner-loop name, variant, parameter name or value, or a torque inner loop in torque mode, is a
  config error naming the field;
* composition: law (10) in velocity mode with ``inner_loop: nn_rise`` at one physics step per control
  sample is the torque-mode NN/RISE policy of the same variant with the documented differences of a held
  command (``v̇_c = v̈_c = 0``, the leader-form NN input for every robot, ``‖e‖ = 0`` in (30) and
  ``α``, the env's ``V``, the float32 command) -- the same trajectory; without those differences it is a
  different (but close) one;
* seeding: environment ``k`` of a batch is bit-identical to a single environment, a reset draws ``V`` from
  the environment's stream, copies and pickles continue identically;
* convergence: law (10) driving the NN/RISE inner loop runs ``rl_followers_nn_rise`` without divergence.

numpy vs numba on each inner loop: ``tests/test_kernels.py`` (its ``CASES``); the fused rollout:
``tests/test_rollout.py``.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.controllers.policies import NNRISEPolicy
from rise_formation_env.sim import step_kernel, tracking_laws
from rise_formation_env.sim.config import ConfigError, load_scenario
from rise_formation_env.sim.core import FormationCore

BACKENDS = ["numpy"] + (["numba"] if step_kernel.HAVE_NUMBA else [])
VEL = {"action_mode": "velocity"}


def _rollout(cfg, backend, seeds, T, acts=None):
    """``T`` control samples of a core over ``cfg`` from ``seeds`` with fixed commands; (pose, vel, tau) per step."""
    core = FormationCore(cfg, len(seeds), backend=backend)
    core.reset(seeds=list(seeds))
    if acts is None:
        rng = np.random.default_rng(5)
        acts = np.broadcast_to(rng.uniform(-0.5, 0.5, (T, 1, core.n_robots, 2)) * core.action_high
                               + np.array([5.0, 0.0]), (T, len(seeds), core.n_robots, 2))
    out = []
    for a in acts:
        core.step(a)
        raw = core.last_raw
        out.append((raw.pose.copy(), raw.velocity.copy(), raw.tau.copy(), raw.obs.copy()))
    return out, core


@pytest.mark.parametrize("backend", BACKENDS)
def test_pi_is_the_default_bit_for_bit(backend):
    base = load_scenario("rl_followers", physics_steps_per_action=5)
    named = load_scenario("rl_followers", physics_steps_per_action=5,
                          **{"action.inner_loop": "pi", "action.inner_variant": "paper", "action.inner_params": {}})
    assert base.action.inner_loop == "pi" and base == named
    a, core = _rollout(base, backend, [4], 30)
    b, _ = _rollout(named, backend, [4], 30)
    assert core.inner_state.shape[-1] == 0 and core.inner_layout is None  # no torque-loop state at all
    for (pa, va, ta, oa), (pb, vb, tb, ob) in zip(a, b):
        assert np.array_equal(pa, pb) and np.array_equal(va, vb) and np.array_equal(ta, tb) and np.array_equal(oa, ob)


@pytest.mark.parametrize("overrides,match", [
    ({"action.inner_loop": "nn_rse"}, r"action\.inner_loop: one of .*did you mean 'nn_rise'"),
    ({"action.inner_loop": "nn_rise", "action.inner_variant": "stabilised_hi"},
     r"action\.inner_variant: unknown variant 'stabilised_hi' of inner loop 'nn_rise' \(did you mean"),
    ({"action.inner_loop": "computed_torque", "action.inner_variant": "stabilised"},
     r"action\.inner_variant: .* one of \['paper'\]"),
    ({"action.inner_loop": "nn_rise", "action.inner_params": {"k3": 2.0}},
     r"action\.inner_params: unknown parameter name\(s\) \['k3'\] of inner loop 'nn_rise'; allowed:"),
    ({"action.inner_loop": "nn", "action.inner_params": {"beta2": 2.0}},
     r"action\.inner_params: unknown parameter name\(s\) \['beta2'\] of inner loop 'nn'"),
    ({"action.inner_loop": "nn_rise", "action.inner_params": {"k_s": -1.0}}, r"action\.inner_params\.k_s: in \(0, "),
    ({"action.inner_loop": "nn_rise", "action.inner_params": {"alpha_mode": "fast"}},
     r"action\.inner_params\.alpha_mode: one of \['printed', 'constant'\]"),
    ({"action.inner_loop": "nn_rise", "action.inner_params": {"N_h": 2.5}}, r"action\.inner_params\.N_h: an integer"),
    ({"action.inner_params": {"k_s": 10.0}}, r"action\.inner_params: .*'pi'; the pi loop's gains are inner_kp"),
    ({"action.inner_variant": "stabilised"}, r"action\.inner_variant: unknown variant 'stabilised' of inner loop 'pi'"),
])
def test_config_errors_name_the_field(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_scenario("paper_scenario1", **VEL, **overrides)


def test_torque_inner_loop_needs_velocity_mode():
    with pytest.raises(ConfigError, match=r"action\.inner_loop: a torque inner loop \('nn'\) .* mode 'torque'"):
        load_scenario("paper_scenario1", **{"action.inner_loop": "nn"})


def test_inner_variants_are_the_controllers_torque_switches():
    """One table: each controller variant is its inner-loop variant plus kinematic switches only."""
    kinematic = {"avoidance", "knn_avoidance"}
    for name, variants in tracking_laws.TORQUE_LAW_VARIANTS.items():
        for v, tl in variants.items():
            full = controllers.VARIANTS[name][v]
            assert {k: full[k] for k in full if k not in kinematic} == tl, (name, v)
    g = tracking_laws.resolve_inner_loop("nn_rise", "stabilised_high_gain", {"K_beta": 3.0})
    assert g["k_s"] == 100.0 and g["alpha_mode"] == "constant" and g["K_beta"] == 3.0 and g["F"] == 10.0


class HeldCommandNNRISE(NNRISEPolicy):
    """The torque-mode NN/RISE policy with the inner loop's documented definitions for a held command:
    ``v̇_c = v̈_c = 0``, the leader-form NN input ``[1, v_c, 0, 0, θ, v̄]`` for every robot, ``‖e‖ = 0`` in
    ``β1`` (30) and ``α``, the command rounded to float32 (what a velocity-mode policy hands the env), the
    torques in float64 (what the env's inner loop applies)."""

    def _kinematics(self, obs):
        k = super()._kinematics(obs)
        hi = np.array([self.config.action.v_max, self.config.action.omega_max])
        k["v_c"] = np.clip(k["v_c"], -hi, hi).astype(np.float32).astype(np.float64)
        k["vcd"], k["vcdd"], k["e"] = 0.0 * k["vcd"], 0.0 * k["vcdd"], 0.0 * k["e"]
        return k

    def _nn(self, k):
        root = self.is_root
        self.is_root = np.ones_like(root)  # the leader's input form
        try:
            return super()._nn(k)
        finally:
            self.is_root = root

    def act_batch(self, obs):
        u = self._step(np.asarray(obs, dtype=np.float64))
        return np.clip(u, -self.action_high, self.action_high)


def _composition_pair(backend, variant, T, policy_cls=HeldCommandNNRISE):
    """Poses of (law (10) + inner loop nn_rise, torque-mode NN/RISE policy) at one physics step per sample."""
    common = dict(noise=False, physics_steps_per_action=1, max_cycles=T + 5)
    env_v = rfe.parallel_env("paper_scenario1", backend=backend, **VEL, **common,
                             **{"action.inner_loop": "nn_rise", "action.inner_variant": variant})
    env_t = rfe.parallel_env("paper_scenario1", backend=backend, **common)
    outer = controllers.make("nn_rise", env_v, variant=variant, backend="numpy")
    params = controllers.VARIANTS["nn_rise"][variant]
    torque = policy_cls(env_t, variant=variant, backend="numpy", **params)
    obs_v, _ = env_v.reset(seed=8)
    obs_t, _ = env_t.reset(seed=8)
    outer.reset(seed=8)
    torque.reset(seed=8)
    lay = env_v.core.inner_layout
    V = env_v.core.inner_state[0, :, lay.v:lay.rise].reshape(-1, tracking_laws.NN_INPUTS_LEADER, lay.N_h)
    n_in = tracking_laws.NN_INPUTS_LEADER
    torque.V[0] = 0.0
    torque.V[0, :, :n_in] = V  # the env's input weights (its STREAM_INNER draw)
    poses = []
    for _ in range(T):
        obs_v, *_rest, info_v = env_v.step(outer.act(obs_v))
        obs_t, *_rest, info_t = env_t.step(torque.act(obs_t))
        poses.append((np.array([info_v[a]["pose"] for a in env_v.possible_agents]),
                      np.array([info_t[a]["pose"] for a in env_t.possible_agents]),
                      np.array([info_v[a]["tau"] for a in env_v.possible_agents]),
                      np.array([info_t[a]["tau"] for a in env_t.possible_agents])))
    W_env = env_v.core.inner_state[0, :, lay.w:lay.v].reshape(-1, lay.N_h, 2)
    return poses, W_env, torque.W[0]


@pytest.mark.parametrize("variant", ["stabilised_high_gain", "constant_alpha"])
def test_inner_nn_rise_driven_by_law_10_is_the_torque_policy_with_a_held_command(variant):
    """Same composition (documented held-command definitions): the same trajectory, torques and weights."""
    poses, W_env, W_pol = _composition_pair("numpy", variant, 120)
    for k, (pv, pt, tv, tt) in enumerate(poses):
        np.testing.assert_allclose(pv, pt, rtol=0, atol=1e-12, err_msg=f"pose, step {k}")
        np.testing.assert_allclose(tv, tt, rtol=0, atol=1e-9, err_msg=f"tau, step {k}")
    assert np.abs(W_pol).max() > 0  # the NN did learn something
    np.testing.assert_allclose(W_env, W_pol, rtol=0, atol=1e-12)


def test_inner_nn_rise_and_the_torque_policy_differ_by_the_held_command_only():
    """The unmodified torque-mode policy uses the analytic v̇_c of (9)-(10), v̈_c of (18), the follower NN input
    and ‖e‖: a different, nearby trajectory (both track the formation)."""
    same, *_ = _composition_pair("numpy", "stabilised_high_gain", 120)
    other, *_ = _composition_pair("numpy", "stabilised_high_gain", 120, policy_cls=NNRISEPolicy)
    d_same = max(np.abs(pv - pt).max() for pv, pt, *_ in same)
    d_other = max(np.abs(pv[:, :2] - pt[:, :2]).max() for pv, pt, *_ in other)
    assert d_same < 1e-11 < 1e-5 < d_other < 0.05


@pytest.mark.skipif("numba" not in BACKENDS, reason="numba not installed")
def test_composition_on_the_compiled_backend():
    poses, W_env, W_pol = _composition_pair("numba", "stabilised_high_gain", 120)
    for k, (pv, pt, _tv, _tt) in enumerate(poses):
        np.testing.assert_allclose(pv, pt, rtol=0, atol=1e-9, err_msg=f"pose, step {k}")
    np.testing.assert_allclose(W_env, W_pol, rtol=0, atol=1e-9)


@pytest.mark.parametrize("backend,E", [(b, 3) for b in BACKENDS]
                         + ([("numba", step_kernel.PARALLEL_MIN_ENVS + 3)] if "numba" in BACKENDS else []))
@pytest.mark.parametrize("inner", ["nn_rise", "nn", "computed_torque"])
def test_env_k_of_a_batch_is_a_single_env(backend, E, inner):
    """Serial and (numba, E >= PARALLEL_MIN_ENVS) prange kernels: environment k is the single environment."""
    cfg = load_scenario("paper_scenario1", **VEL, physics_steps_per_action=2, max_cycles=50,
                        **{"action.inner_loop": inner, "action.inner_variant": "paper"})
    T = 12
    batch, _ = _rollout(cfg, backend, list(range(20, 20 + E)), T)
    single, core = _rollout(cfg, backend, [21], T)
    for (pb, vb, tb, ob), (ps, vs, ts, os_) in zip(batch, single):
        assert np.array_equal(pb[1], ps[0]) and np.array_equal(tb[1], ts[0]) and np.array_equal(ob[1], os_[0])


def test_input_weights_come_from_the_environment_stream():
    cfg = load_scenario("rl_followers_nn_rise")
    core = FormationCore(cfg, 2, backend="numpy")
    core.reset(seeds=[3, 3])
    lay = core.inner_layout
    V = core.inner_state[..., lay.v:lay.rise]
    assert np.array_equal(V[0], V[1])  # same seed, same draw
    bound = 1.0 / np.sqrt(tracking_laws.NN_INPUTS_LEADER)
    assert np.all(np.abs(V) < bound) and V.std() > 0.5 * bound / np.sqrt(3)  # U(-1, 1)/sqrt(10)
    assert not np.array_equal(V[0, 0], V[0, 1])  # per robot
    assert np.all(core.inner_state[..., :lay.v] == 0) and np.all(core.inner_state[..., lay.rise:lay.sig] == 0)
    V0 = V[0].copy()
    core.reset(mask=np.array([True, False]), seeds=[None])  # an unseeded reset continues the key sequence
    assert not np.array_equal(core.inner_state[0, :, lay.v:lay.rise], V0)
    core.reset(mask=np.array([True, False]), seeds=[3])
    assert np.array_equal(core.inner_state[0, :, lay.v:lay.rise], V0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_copies_and_pickles_continue_identically(backend):
    env = rfe.parallel_env("rl_followers_nn_rise", backend=backend, physics_steps_per_action=4)
    obs, _ = env.reset(seed=1)
    acts = {a: np.array([0.5, 0.02], dtype=np.float32) for a in env.possible_agents}
    for _ in range(3):
        env.step(acts)
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    ref = [env.step(acts)[0] for _ in range(3)]
    for twin in twins:
        got = [twin.step(acts)[0] for _ in range(3)]
        for a_, b_ in zip(ref, got):
            for name in a_:
                assert np.array_equal(a_[name], b_[name])


@pytest.mark.skipif("numba" not in BACKENDS, reason="numba not installed")
def test_law_10_with_the_nn_rise_inner_loop_completes_rl_followers():
    """Closed loop, noise and disturbances on: every follower's steady-state errors stay bounded and small."""
    env = rfe.parallel_env("rl_followers_nn_rise", backend="numba")
    assert env.core.inner_loop == "nn_rise" and env.core.inner_gains["k_s"] == 100.0
    pol = controllers.make("nn_rise", env, variant="stabilised_high_gain")
    obs, _ = env.reset(seed=100)
    pol.reset(seed=100)
    sep, brg, n = [], [], 0
    while env.agents:
        obs, _r, _te, _tr, info = env.step(pol.act(obs))
        n += 1
        sep.append([abs(info[a]["separation_error"]) for a in pol.agents])
        brg.append([abs(info[a]["bearing_error"]) for a in pol.agents])
    assert n == env.config.sim.max_cycles and not info["F1"]["diverged"]
    half = n // 2
    assert np.all(np.mean(sep[half:], axis=0) < 0.15) and np.all(np.mean(brg[half:], axis=0) < 0.1)


def test_evaluate_command_and_shipped_velocity_models_on_the_inner_loop_scenario(tmp_path, capsys):
    """``rise-formation evaluate --scenario rl_followers_nn_rise`` runs law (10) over the NN/RISE inner loop, and
    every shipped model folder trained in velocity mode passes its interface check there (same observation
    and action layouts: the inner loop is not part of a model's interface)."""
    import glob
    import json
    import os

    from rise_formation_env.cli import main
    from rise_formation_env.learning import model_folders

    js = tmp_path / "r.json"
    assert main(["evaluate", "--scenario", "rl_followers_nn_rise", "--controller", "nn_rise", "--max-cycles", "100",
                 "--seeds", "0", "--json", str(js), "--quiet"]) == 0
    assert "nn_rise [stabilised_high_gain] on rl_followers_nn_rise" in capsys.readouterr().out
    data = json.loads(js.read_text())
    assert data["scenario_config"]["action"]["inner_loop"] == "nn_rise"  # the result records the inner loop
    assert data["completed_seeds"] == [0] and data["diverged"]["count"] == 0
    env = rfe.parallel_env("rl_followers_nn_rise")
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "baselines", "models")
    checked = 0
    for meta_path in sorted(glob.glob(os.path.join(root, "*", "meta.json"))):
        meta = model_folders.read_meta(os.path.dirname(meta_path))
        if meta.action_mode == "velocity":
            model_folders.check_compatible(meta, env)
            checked += 1
    assert checked >= 1 or not os.path.isdir(root)
