"""info_mode="numeric": the default infos, value for value, as fixed-shape numeric arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.envs import vector
from rise_formation_env.sim.config import ConfigError, load_scenario
from rise_formation_env.envs.numeric_infos import INFO_DTYPES

# a low speed limit makes full torques diverge within ~10 steps (cause code 2)
DIVERGING = {"termination.max_speed": 20.0, "max_cycles": 400}


def _same(default, numeric, config) -> None:
    assert default.keys() == numeric.keys()
    for k, d in default.items():
        n = numeric[k]
        assert isinstance(n, np.ndarray) and n.dtype == INFO_DTYPES[k], k
        if k == "divergence_cause":
            assert rfe.divergence_cause(n, config) == d
        elif k == "divergence_time":
            assert (d is None and math.isnan(n)) or n == d
        else:
            np.testing.assert_array_equal(n, np.asarray(d, dtype=n.dtype), err_msg=k)
            assert np.shape(d) == n.shape, k


@pytest.mark.parametrize("scenario, overrides", [("paper_scenario2", {"max_cycles": 60}),
                                                 ("paper_scenario1", DIVERGING)])
def test_numeric_matches_default_value_for_value(scenario, overrides):
    envs = [rfe.parallel_env(scenario, info_mode=m, **overrides) for m in ("default", "numeric")]
    outs = [e.reset(seed=3) for e in envs]
    _, d_inf = outs[0]
    _, n_inf = outs[1]
    shapes = {a: {k: v.shape for k, v in n_inf[a].items()} for a in n_inf}
    rng = np.random.default_rng(0)
    causes = set()
    steps = 0
    while envs[0].agents:
        hi = envs[0].action_space("L").high
        act = {a: (hi * rng.choice([-1.0, 1.0, 1.0], size=2)).astype(np.float32) for a in envs[0].agents}
        if overrides is DIVERGING:
            act = {a: hi.copy() for a in envs[0].agents}  # full forward torque: speeds up until |v| > 20
        d_out = envs[0].step(act)
        n_out = envs[1].step(act)
        steps += 1
        for k in range(4):  # obs, rewards, terms, truncs identical
            for a in d_out[k]:
                np.testing.assert_array_equal(d_out[k][a], n_out[k][a])
        d_inf, n_inf = d_out[4], n_out[4]
        assert d_inf.keys() == n_inf.keys() == set(shapes)
        for a in d_inf:
            _same(d_inf[a], n_inf[a], envs[0].config)
            assert {k: v.shape for k, v in n_inf[a].items()} == shapes[a]  # fixed shapes, reset included
            causes.add(int(n_inf[a]["divergence_cause"]))
    if overrides is DIVERGING:
        assert steps < 400 and causes == {0, 2}
        assert rfe.divergence_cause(2, envs[0].config) == "|v| > 20.0 m/s"
        assert n_inf["F1"]["diverged"] == 1 and n_inf["F1"]["divergence_time"] > 0


def test_code_table_is_the_core_table():
    cfg = load_scenario("paper_scenario1")
    core = rfe.FormationCore(cfg, num_envs=1, backend="numpy")
    assert sorted(rfe.DIVERGENCE_CAUSES) == list(range(5))
    for code in rfe.DIVERGENCE_CAUSES:
        assert rfe.divergence_cause(code, cfg) == core.cause_name(code)
    assert rfe.divergence_cause(0) == "none"
    with pytest.raises(ValueError, match=r"divergence_cause: code in \[0, 1, 2, 3, 4\]"):
        rfe.divergence_cause(7)


def test_vector_numeric_matches_default():
    kw = dict(DIVERGING, max_cycles=200)
    venvs = [vector.make("paper_scenario1", 3, info_mode=m, **kw) for m in ("default", "numeric")]
    d = venvs[0].reset(seed=1)[1]
    n = venvs[1].reset(seed=1)[1]
    hi = venvs[0].single_action_space.high
    act = np.broadcast_to(hi, (3, venvs[0].n_agents, 2)).copy()
    act[1] *= 0.0  # environment 1 does not diverge
    seen_final = False
    for _ in range(40):
        for k in n:
            if k in ("robots", "final_info"):
                continue
            if k == "divergence_cause":
                assert n[k].dtype == np.int8
                assert [rfe.divergence_cause(c, venvs[0].config) for c in n[k]] == list(d[k])
            else:
                np.testing.assert_array_equal(n[k], d[k], err_msg=k)
                assert n[k].dtype.kind in "fi" or k.startswith("_"), k
        if "final_info" in n:
            seen_final = True
            assert n["final_info"]["divergence_cause"].dtype == np.int8
        d = venvs[0].step(act)[4]
        n = venvs[1].step(act)[4]
    assert seen_final


def test_config_field_and_bad_value():
    assert load_scenario("rl_followers", **{"info.mode": "numeric"}).info.mode == "numeric"
    assert load_scenario({"base": "rl_followers", "info": {"mode": "numeric"}}).info.mode == "numeric"
    assert load_scenario("rl_followers").info.mode == "default"
    with pytest.raises(ConfigError, match=r"info\.mode: one of \['default', 'numeric'\], got 'str'"):
        rfe.parallel_env("rl_followers", info_mode="str")
    with pytest.raises(ConfigError, match="info"):
        load_scenario({"base": "rl_followers", "info": {"modes": "numeric"}})
