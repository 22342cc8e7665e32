"""Edge inputs at every face.

Each test is the regression test of one defect of the fault campaign: a bad
input fails at once, with an error that names the field (or agent, or
variable) and what is allowed, and never changes the state; an accepted
extreme input runs without floating-point warnings (the module runs every
test with warnings as errors).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import ConfigError, load_scenario
from rise_formation_env.envs import vector

pytestmark = pytest.mark.filterwarnings("error")

ZERO = np.zeros(2)


def _zeros(env):
    return {a: ZERO.copy() for a in env.agents}


# -- 3: action validation ---------------------------------------------------------------------


def test_masked_array_action_is_refused_and_state_unchanged():
    env = rfe.parallel_env("paper_scenario1", max_cycles=20)
    env.reset(seed=0)
    env.step(_zeros(env))
    before = env.state().copy()
    acts = _zeros(env)
    acts["F2"] = np.ma.masked_array([np.nan, 0.0], mask=[True, False])
    with pytest.raises(ValueError, match=r"agent 'F2'.*masked"):
        env.step(acts)
    np.testing.assert_array_equal(env.state(), before)
    # a masked array without masked entries is its data
    acts["F2"] = np.ma.masked_array([1.0, 0.0], mask=[False, False])
    obs, rew, term, trunc, infos = env.step(acts)
    assert not infos["F2"]["diverged"] and np.isfinite(rew["F2"])
    # the batched face refuses it too
    venv = vector.make("paper_scenario1", 2, max_cycles=20)
    venv.reset(seed=0)
    a = np.ma.masked_array(np.zeros((2, 6, 2)), mask=np.zeros((2, 6, 2), bool))
    a.mask[1, 3, 0] = True
    with pytest.raises(ValueError, match="masked"):
        venv.step(a)


@pytest.mark.parametrize("bad", [[1.0, True], (0.0, np.bool_(False)), [True, False]])
def test_bools_in_action_lists_are_refused(bad):
    env = rfe.parallel_env("paper_scenario1", max_cycles=20)
    env.reset(seed=0)
    acts = _zeros(env)
    acts["F1"] = bad
    with pytest.raises(TypeError, match=r"agent 'F1'.*bools"):
        env.step(acts)
    venv = vector.make("paper_scenario1", 1, max_cycles=20)
    venv.reset(seed=0)
    nested = [[[0.0, 0.0]] * 5 + [list(bad)]]
    with pytest.raises(TypeError, match="bools"):
        venv.step(nested)


def test_huge_finite_actions_are_clipped_without_warnings():
    env = rfe.parallel_env("paper_scenario1", max_cycles=20)
    env.reset(seed=0)
    acts = {a: np.array([1.7e308, 1.7e308]) for a in env.agents}  # the sum of a row overflows
    obs, rew, term, trunc, infos = env.step(acts)
    tmax = env.config.robot.tau_max
    assert np.allclose(np.abs(infos["L"]["tau"]), tmax)
    venv = vector.make("paper_scenario1", 2, max_cycles=20)
    venv.reset(seed=0)
    venv.step(np.full((2, 6, 2), 1.7e308))
    single = vector.make_single_agent_env("paper_scenario1", max_cycles=20)
    single.reset(seed=0)
    single.step(np.array([1.7e308, 1.7e308]))


# -- 5: validation at construction -------------------------------------------------------------


@pytest.mark.parametrize(
    "override,pattern",
    [
        ({"controller.name": "bogus"}, r"^controller\.name: unknown controller 'bogus'; one of .*'nn_rise'"),
        ({"controller.name": "nn_rse"}, r"^controller\.name: .*did you mean 'nn_rise'"),
        ({"controller.variant": "stabilized"}, r"^controller\.variant: .*did you mean 'stabilised'"),
        ({"controller.params": {"k_s": -1}}, r"^controller\.params\.k_s: in \(0, "),
        ({"controller.params": {"k_s": 10**80}}, r"^controller\.params\.k_s: in \[0, 1e\+06\], got an integer of 81"),
        ({"controller.params": {"k_s": float("nan")}}, r"^controller\.params\.k_s: a finite number"),
        ({"controller.params": {"k_s": "big"}}, r"^controller\.params\.k_s: a finite number"),
        ({"controller.params": {"kk1": 1.0}}, r"^controller\.params: unknown .*'kk1'.*did you mean 'k1'"),
        ({"controller.params": {"N_h": 10**6}}, r"^controller\.params\.N_h: an integer in \[1, "),
        ({"controller.params": {"avoidance": "stabilised", "s_full": 2.0}}, r"^controller\.params\.s_full: < s_d"),
        ({"robot.mass": 10**400}, r"^robot\.mass: a finite number .*integer of 401 digits"),
        ({"sim.dt": 10**400}, r"^sim\.dt: a finite number"),
        ({"reference.y0": 10**400}, r"^reference\.y0: a finite number"),
        ({"sim.max_cycles": 10**400}, r"^sim\.max_cycles: an integer in \[1, 10\*\*15\]"),
        ({"sim.physics_steps_per_action": 2**63}, r"^sim\.physics_steps_per_action: an integer in \[1, 100000\]"),
        ({"effects.noise_velocity": 1e308}, r"^effects\.noise_velocity: a finite number with \|x\| <= 1e\+12"),
        ({"effects.disturbance_std": 1.7e308}, r"^effects\.disturbance_std: a finite number"),
        ({"action.v_max": 1e308}, r"^action\.v_max: a finite number"),
        ({"termination.max_speed": 1e308}, r"^termination\.max_speed: a finite number"),
        ({"init.speed": -1e308}, r"^init\.speed: a finite number"),
        ({"robot.friction_default": [0.0, 0.0, 1e308, 0.0]}, r"^robot\.friction_default\[2\]: a finite number"),
        ({"robot.tau_max": 5e-324}, r"^robot\.tau_max: 0 or a number with 1e-100 <= \|x\|"),  # found by the campaign
    ],
)
def test_bad_values_fail_at_construction(override, pattern):
    with pytest.raises(ConfigError, match=pattern):
        rfe.parallel_env("paper_scenario1", **override)
    with pytest.raises(ConfigError, match=pattern):
        vector.make("paper_scenario1", 2, **override)


def test_malformed_yaml_names_file_line_and_column(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("sim:\n  dt: 0.001\n   max_cycles: 10\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"broken\.yaml.*not valid YAML, line 3, column \d+"):
        load_scenario(str(p))
    p.write_text("sim: {dt: [0.001\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"broken\.yaml.*line \d+, column \d+"):
        rfe.parallel_env(str(p))


def test_bogus_backend_variable_is_named(monkeypatch):
    monkeypatch.setenv("RISE_FORMATION_BACKEND", "bogus")
    with pytest.raises(ValueError, match=r"RISE_FORMATION_BACKEND.*one of \['numba', 'numpy'\].*'bogus'"):
        rfe.parallel_env("paper_scenario1")
    from rise_formation_env.sim import backends
    from rise_formation_env import controllers
    from rise_formation_env.controllers import sample_kernel as policy_kernels
    from rise_formation_env.sim import core

    # one selection function for the env core and the policies
    assert core.default_backend is backends.default_backend is policy_kernels.default_backend
    monkeypatch.setenv("RISE_FORMATION_BACKEND", "numpy")
    env = rfe.parallel_env("paper_scenario1")
    assert env.core.backend == "numpy" and controllers.make("nn", env).backend == "numpy"


# -- 6: bounded construction -----------------------------------------------------------------------


@pytest.mark.parametrize("override", [{"reference.period": 1e-6}, {"max_cycles": 10**12}])
def test_figure_eight_construction_is_bounded(override):
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"^reference\.period: a figure_eight .* bump turns.*MiB"):
        rfe.parallel_env("paper_scenario1", **{"reference.kind": "figure_eight", **override})
    assert time.perf_counter() - t0 < 5.0
    # a long horizon without precomputed turns is fine
    rfe.parallel_env("paper_scenario1", max_cycles=10**12).reset(seed=0)


def test_formation_validation_is_linear_in_robots():
    """A column of 4,000 custom edges validates in well under a second (it was ~n^3: 2,000
    followers took 9 s); the walk that names a cycle is linear too."""
    n = 4000
    fol = [{"name": f"F{k}", "leader": "L" if k == 1 else f"F{k - 1}", "separation": 2.0, "bearing_deg": 180.0}
           for k in range(1, n + 1)]
    t0 = time.perf_counter()
    cfg = load_scenario("paper_scenario1", **{"formation.preset": "custom", "formation.followers": fol})
    assert cfg.formation.followers[-1].name == f"F{n}"
    fol[0] = dict(fol[0], leader=f"F{n}")  # close the column into a ring
    with pytest.raises(ConfigError, match=r"^formation\.followers: cycle in the formation graph: F1 -> F4000"):
        load_scenario("paper_scenario1", **{"formation.preset": "custom", "formation.followers": fol})
    assert time.perf_counter() - t0 < 4.0


def test_size_limits_refuse_with_a_memory_estimate():
    from rise_formation_env.sim.core import MAX_ROBOT_SLOTS
    from rise_formation_env.sim.formation import MAX_FOLLOWERS

    from rise_formation_env.sim import core, formation

    assert formation._BYTES_PER_ROBOT == core.memory_estimate(1, 1)  # one estimate
    with pytest.raises(ConfigError, match=rf"^formation\.n_followers: at most {MAX_FOLLOWERS}.*MiB per environment"):
        load_scenario("paper_scenario1", **{"formation.preset": "column", "formation.n_followers": 10**9})
    with pytest.raises(ConfigError, match=r"^formation\.n_followers: at most .*more memory than any machine"):
        load_scenario("paper_scenario1", **{"formation.preset": "column", "formation.n_followers": 10**400})
    with pytest.raises(ValueError, match=rf"num_envs: .* exceeds the limit of {MAX_ROBOT_SLOTS}.*GiB"):
        vector.make("paper_scenario1", MAX_ROBOT_SLOTS // 6 + 1)


# -- 7: seeds -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [float("nan"), float("inf"), 3.0, [1]])
def test_bad_seeds_name_seed(seed):
    env = rfe.parallel_env("paper_scenario1", max_cycles=5)
    with pytest.raises((TypeError, ValueError), match=r"^seed: an integer >= 0 or None"):
        env.reset(seed=seed)
    single = vector.make_single_agent_env("paper_scenario1", max_cycles=5)
    with pytest.raises((TypeError, ValueError), match=r"^seed: an integer >= 0 or None"):
        single.reset(seed=seed)
    venv = vector.make("paper_scenario1", 1, max_cycles=5)
    with pytest.raises((TypeError, ValueError), match=r"^seed(\[0\])?: an integer >= 0"):
        venv.reset(seed=seed if seed != [1] else [1.5])
    env.reset(seed=np.int64(3))  # numpy integers are integers


# -- 8: after a non-finite state -------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_non_finite_state_end_keeps_state_and_infos_finite(backend):
    env = rfe.parallel_env("paper_scenario1", backend=backend, max_cycles=50)
    env.reset(seed=0)
    for _ in range(3):
        obs, rew, term, trunc, infos = env.step(_zeros(env))
    last_pose = infos["F2"]["pose"].copy()
    env.core.vel[0, 2, 0] = np.inf  # F2's speed blows up: the next state is non-finite
    obs, rew, term, trunc, infos = env.step(_zeros(env))
    i = infos["F2"]
    assert term["F2"] and i["diverged"] and i["divergence_cause"] == "non-finite state"
    state = env.state()
    assert np.isfinite(state).all() and env.state_space.contains(state)
    np.testing.assert_array_equal(i["pose"], last_pose)  # the last finite state is kept
    for a, info in infos.items():
        for k, v in info.items():
            if k.startswith("clearance"):  # +inf: no obstacles (documented); kept as such
                assert k != "clearance_obstacles" or v == np.inf, (a, k, v)
                assert not np.isnan(v) and v > 0, (a, k, v)
            elif isinstance(v, (float, np.ndarray)):
                assert np.all(np.isfinite(v)), (a, k, v)
        assert env.observation_space(a).contains(obs[a]) and np.isfinite(rew[a])
    # the batched face: the ending step's infos are finite too
    venv = vector.make("paper_scenario1", 3, backend=backend, max_cycles=50)
    venv.reset(seed=0)
    for _ in range(2):
        venv.step(np.zeros((3, 6, 2)))
    venv.core.q[1, 3, 1] = np.nan
    obs, rew, term, trunc, infos = venv.step(np.zeros((3, 6, 2)))
    fin = infos["final_info"]
    assert term[1].all() and fin["divergence_cause"][1] == "non-finite state"
    for k in ("pose", "velocity", "tau", "separation_error", "bearing_error", "reward_formation"):
        assert np.isfinite(fin[k]).all() and np.isfinite(infos[k]).all(), k
    assert np.isfinite(venv.state()).all() and np.isfinite(obs).all() and np.isfinite(rew).all()


# -- 9: the AEC face -----------------------------------------------------------------------------------


def test_aec_rejects_a_bad_action_at_the_agents_own_turn():
    aec = rfe.env("paper_scenario1", max_cycles=20)
    aec.reset(seed=0)
    assert aec.agent_selection == "L"
    with pytest.raises(ValueError, match=r"agent 'L'.*finite"):
        aec.step(np.array([np.nan, 0.0]))
    assert aec.agent_selection == "L"  # nothing stored, the cycle is usable
    with pytest.raises(ValueError, match=r"agent 'L'.*shape"):
        aec.step(np.zeros(3))
    for _ in range(len(aec.agents)):  # a valid cycle after the errors
        aec.step(np.zeros(2, np.float32))
    assert aec.agent_selection == "L" and not any(aec.terminations.values())
    ref = rfe.env("paper_scenario1", max_cycles=20)
    ref.reset(seed=0)
    for _ in range(len(ref.agents)):
        ref.step(np.zeros(2, np.float32))
    np.testing.assert_array_equal(aec.state(), ref.state())


# -- 11: messages ---------------------------------------------------------------------------------------


def test_single_agent_after_truncation_says_reset():
    env = vector.make_single_agent_env("paper_scenario1", max_cycles=2)
    env.reset(seed=0)
    env.step(ZERO)
    *_, trunc, _ = env.step(ZERO)
    assert trunc
    with pytest.raises(RuntimeError, match=r"call env\.reset\(\)") as err:
        env.step(ZERO)
    assert "reset_mask" not in str(err.value)


def test_sb3_wrong_size_action_names_the_expected_shape():
    pytest.importorskip("stable_baselines3")
    venv = vector.make_sb3_vec_env("paper_scenario1", 2, max_cycles=5)
    venv.reset()
    with pytest.raises(ValueError, match=r"actions: shape \(num_envs, 2\) = \(12, 2\).*got \(11, 2\)"):
        venv.step(np.zeros((11, 2), np.float32))
    obs, *_ = venv.step(np.zeros((12, 2), np.float32))  # still usable
    assert obs.shape == (12, 24)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_extreme_accepted_config_keeps_infos_finite(backend):
    """The smallest accepted wheel radius (1e-100 m) makes the robots run away at once: every
    episode diverges, and state and infos stay finite (clearances: +inf or > 0, never NaN)."""
    env = rfe.parallel_env("paper_scenario1", backend=backend, max_cycles=100, **{"robot.wheel_radius": 1e-100})
    env.reset(seed=0)
    ended = 0
    for k in range(100):
        if not env.agents:
            env.reset()
            ended += 1
        obs, rew, term, trunc, infos = env.step({a: np.full(2, 5.0 * (-1) ** k) for a in env.agents})
        assert np.isfinite(env.state()).all()
        for a, info in infos.items():
            for key, v in info.items():
                if key.startswith("clearance"):  # +inf: no obstacle in Scenario I (documented), never NaN
                    assert not np.isnan(v) and v > 0, (k, a, key, v)
                elif isinstance(v, (float, np.ndarray)):
                    assert np.all(np.isfinite(v)), (k, a, key, v)
    assert ended > 0  # it did diverge


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_overflowing_outputs_of_a_finite_state_keep_the_last_finite_values(backend):
    """A state at the edge of the float range (finite) whose errors overflow to inf: the
    diverged step reports the last finite state and errors (a wheel radius of 1e-300 m did this
    before such radii were refused at construction)."""
    env = rfe.parallel_env("paper_scenario1", backend=backend, max_cycles=50)
    env.reset(seed=0)
    obs, rew, term, trunc, infos = env.step(_zeros(env))
    last = {a: (i["pose"].copy(), i["separation_error"]) for a, i in infos.items()}
    env.core.q[0, 2, :2] = 1.7e308
    obs, rew, term, trunc, infos = env.step(_zeros(env))
    assert all(term.values()) and infos["F2"]["diverged"]
    assert np.isfinite(env.state()).all() and env.state_space.contains(env.state())
    for a, info in infos.items():
        for key, v in info.items():
            if not key.startswith("clearance") and isinstance(v, (float, np.ndarray)):
                assert np.all(np.isfinite(v)), (a, key, v)
    np.testing.assert_array_equal(infos["F2"]["pose"], last["F2"][0])
    assert infos["F2"]["separation_error"] == last["F2"][1]
