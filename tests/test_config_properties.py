"""Property-based campaign over scenario configurations.

Hypothesis draws dotted overrides and whole scenario dicts -- every leaf field
of the shipped Scenario I / II configurations, with values of the wrong type,
out of range, NaN, +-inf, near 1e308, huge integers, plus unknown keys -- and
checks the two halves of the configuration contract:

* an invalid input fails **at construction** with a :class:`ConfigError` that
  names the field (its dotted path, or for a cross-field rule the field it
  constrains) -- never another exception, never later;
* an accepted input runs 100 steps (resetting when an episode ends) with
  finite observations inside the observation space, a finite ``state()``
  inside the state space, finite rewards and finite infos (the documented
  exception: ``clearance*`` is ``+inf`` when there is nothing to be near), and
  without a floating-point ``RuntimeWarning``.

CI runs the small ``ci`` profile (a few seconds per property). The large
campaign runs locally with::

    RISE_FORMATION_HYPOTHESIS=campaign python -m pytest -q tests/test_config_properties.py

(``campaign``: 3,000 examples per property, no deadline; ``ci``: 50).
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="hypothesis not installed (pip install -e '.[test]')")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import rise_formation_env as rfe  # noqa: E402
from rise_formation_env import ConfigError  # noqa: E402
from rise_formation_env.sim.config import load_scenario, to_dict  # noqa: E402

settings.register_profile("ci", max_examples=50, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("campaign", max_examples=3000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
PROFILE = os.environ.get("RISE_FORMATION_HYPOTHESIS", "ci")

STEPS = 100
BASES = ("paper_scenario1", "paper_scenario2")
#: values that keep a step cheap (the run checks 100 steps of every accepted config)
SMALL_INTS = {"sim.physics_steps_per_action": (0, 30), "formation.n_followers": (0, 30), "sim.max_cycles": (-2, 150)}
#: plausible strings of the enumerated fields (and a few misspellings)
STRINGS = {
    "action.mode": ["torque", "velocity", "force", "Torque"],
    "formation.preset": ["wedge", "column", "line", "diamond", "custom", "wedgee"],
    "formation.leader_name": ["L", "", "F1", "Boss"],
    "reference.kind": ["constant", "bump_turns", "circle", "sinusoid", "figure_eight", "waypoints", "spiral"],
    "controller.name": ["nn_rise", "nn", "computed_torque", "nn_rse", "pid"],
    "controller.variant": ["paper", "stabilised", "stabilised_high_gain", "constant_alpha", "stabilized"],
}
INF_OK = ("clearance", "clearance_obstacles", "clearance_robots")  # +inf: nothing to be near


def _leaves(d, prefix=""):
    """(dotted path, default value) of every leaf of a config dict (lists of dicts: their elements)."""
    for k, v in d.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict) and v and path not in ("robot.friction_table",):
            yield from _leaves(v, path + ".")
        else:
            yield path, v


LEAVES = {base: dict(_leaves(to_dict(load_scenario(base)))) for base in BASES}
for _b in BASES:  # fields whose default is empty or null, with a meaningful value to try
    LEAVES[_b].update({"controlled": ["F1", "F3"], "controller.params": {"k_s": 35.0}, "init.speed": 5.0})

_huge_int = st.integers(min_value=10**15, max_value=10**400).map(lambda x: x if x % 2 else -x)
_extreme_float = st.sampled_from([1e308, -1e308, 1.7e308, 1e12, 1.0000001e12, 5e-324, -0.0, 1e-300])
_wrong_type = st.one_of(st.text(max_size=4), st.booleans(), st.none(), st.lists(st.integers(0, 3), max_size=3),
                        st.dictionaries(st.sampled_from(["a", "x"]), st.integers(0, 2), max_size=1))


def _number(default: float):
    return st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.floats(min_value=-3 * abs(default) - 1, max_value=3 * abs(default) + 1),
        st.just(default),
        _extreme_float,
        _huge_int,
        st.integers(-5, 50),
    )


def value_for(path: str, default):
    """A strategy of values (valid and invalid) for the field ``path`` whose default is ``default``."""
    if path in SMALL_INTS:
        lo, hi = SMALL_INTS[path]
        return st.one_of(st.integers(lo, hi), st.floats(allow_nan=True), _huge_int, _wrong_type)
    if path in STRINGS:
        return st.one_of(st.sampled_from(STRINGS[path]), st.text(max_size=6), _wrong_type, st.integers(0, 3))
    if path == "controlled":
        return st.one_of(st.lists(st.sampled_from(["L", "F1", "F2", "F5", "F9", ""]), max_size=3), _wrong_type)
    if path == "controller.params":
        keys = st.sampled_from(["k_s", "leader_k_s", "k1", "F", "N_h", "beta1_max", "alpha_mode", "seed", "kk1",
                                "s_full", "avoidance", "backend"])
        return st.dictionaries(keys, st.one_of(_number(10.0), st.sampled_from(["constant", "numpy", "stabilised"]),
                                               st.none(), st.booleans()), max_size=3)
    if isinstance(default, bool):
        return st.one_of(st.booleans(), _wrong_type, st.integers(0, 1), st.floats(allow_nan=True))
    if isinstance(default, (int, float)) or default is None:
        return st.one_of(_number(float(default or 1.0)), _wrong_type)
    if isinstance(default, str):
        return st.one_of(st.text(max_size=8), _wrong_type)
    if isinstance(default, list) and default and isinstance(default[0], (int, float)):
        return st.one_of(st.lists(_number(float(default[0])), min_size=len(default), max_size=len(default)),
                         st.lists(st.floats(-1, 1), max_size=len(default) + 1), _wrong_type)
    if isinstance(default, list) and default and isinstance(default[0], dict):  # turns, circles
        item = default[0]
        return st.one_of(
            st.lists(st.fixed_dictionaries({k: value_for(f"{path}[].{k}", v) for k, v in item.items()}),
                     max_size=2),
            st.lists(st.just(item), max_size=3),
            _wrong_type,
        )
    return st.one_of(_wrong_type, st.just(default))


@st.composite
def override(draw, base: str):
    """One dotted override ``(path, value)``, or an unknown key."""
    if draw(st.integers(0, 9)) == 0:
        section = draw(st.sampled_from(["sim", "robot", "effects", "reference", "termination", "formation"]))
        return f"{section}.{draw(st.sampled_from(['dtt', 'mas', 'noize', 'x']))}", 1.0
    path = draw(st.sampled_from(sorted(LEAVES[base])))
    return path, draw(value_for(path, LEAVES[base][path]))


def _names_field(msg: str, paths) -> bool:
    """Whether a ConfigError message names one of ``paths`` (a dotted path, a parent of it, or, for
    a cross-field rule, its leaf name)."""
    for p in paths:
        parts = p.replace("[]", "").split(".")
        for k in range(len(parts), 0, -1):
            if msg.startswith(".".join(parts[:k])):
                return True
        if parts[-1] in msg:
            return True
    return False


def _check_run(env) -> None:
    """100 steps (resetting after an episode ends) with finite, in-space outputs."""
    rng = np.random.default_rng(0)
    obs, infos = env.reset(seed=0)
    for k in range(STEPS):
        if not env.agents:
            obs, infos = env.reset()
        _check_outputs(env, obs, infos)
        acts = {a: rng.uniform(-1, 1, 2) * env.action_space(a).high for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        assert all(math.isfinite(r) for r in rew.values()), rew
        _check_outputs(env, obs, infos)


def _check_outputs(env, obs, infos) -> None:
    state = env.state()
    assert np.isfinite(state).all() and env.state_space.contains(state), state
    for a, o in obs.items():
        assert np.isfinite(o).all() and env.observation_space(a).contains(o), (a, o)
    for a, info in infos.items():
        for key, v in info.items():
            if isinstance(v, (bool, str)) or v is None:
                continue
            arr = np.asarray(v, dtype=float)
            bad = ~np.isfinite(arr)
            if key in INF_OK:
                bad &= ~(arr == np.inf)
            assert not bad.any(), (a, key, v)


def _construct_and_run(make, paths) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            env = make()
        except ConfigError as exc:
            assert _names_field(str(exc), paths), (paths, str(exc))
            return
        _check_run(env)


@settings(settings.get_profile(PROFILE))
@given(base=st.sampled_from(BASES), data=st.data())
def test_dotted_overrides(base, data):
    path, value = data.draw(override(base))
    _construct_and_run(lambda: rfe.parallel_env(base, **{path: value}), [path])


@settings(settings.get_profile(PROFILE))
@given(base=st.sampled_from(BASES), data=st.data())
def test_whole_config_dicts(base, data):
    cfg = to_dict(load_scenario(base))
    paths = []
    for _ in range(data.draw(st.integers(1, 4))):
        path, value = data.draw(override(base))
        paths.append(path)
        cur = cfg
        parts = path.split(".")
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = value
    _construct_and_run(lambda: rfe.parallel_env(cfg), paths)
