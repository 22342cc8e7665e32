"""Scenario configuration: shipped scenarios, validation messages, overrides, inheritance, roundtrip."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import yaml

import rise_formation_env as rfe
from rise_formation_env.sim.config import (
    ALIASES,
    ConfigError,
    ScenarioConfig,
    available_scenarios,
    load_scenario,
    to_dict,
)


def test_every_shipped_scenario_loads_and_builds_an_env():
    names = available_scenarios()
    assert {"paper_scenario1", "paper_scenario2"} <= set(names)
    sizes = {}
    for n in names:
        cfg = load_scenario(n)
        assert isinstance(cfg, ScenarioConfig) and cfg.name == n
        env = rfe.parallel_env(n, max_cycles=2)
        obs, _ = env.reset(seed=0)
        assert set(obs) == set(env.possible_agents)
        sizes[n] = len(env.robots)
        env.close()
    assert max(sizes.values()) >= 20  # at least one larger formation


def test_paper_scenario1_matches_model_md():
    c = load_scenario("paper_scenario1")
    assert (c.sim.dt, c.sim.physics_steps_per_action, c.sim.max_cycles) == (0.001, 1, 40000)
    assert c.effects.friction and c.effects.disturbance and c.effects.noise
    assert (c.effects.disturbance_std, c.effects.noise_velocity, c.effects.noise_separation,
            c.effects.noise_bearing) == (2.0, 0.25, 0.1, 0.05)
    r = c.robot
    assert (r.mass, r.inertia, r.axle_half_length, r.wheel_radius, r.front_distance) == (5, 3, 0.175, 0.08, 0.4)
    assert (r.body_radius, r.body_offset) == (0.35, 0.2)
    assert c.formation.preset == "wedge" and c.formation.separation == 2.0 and c.formation.bearing_deg == 120
    assert c.init.offset == 0.2 and c.init.heading_offset_deg == 0.0 and c.init.speed is None
    ideal = load_scenario("paper_scenario1_ideal")
    assert not ideal.effects.noise and not ideal.effects.disturbance and ideal.effects.friction


@pytest.mark.parametrize("key", ["sim.dtt", "effects.noize", "robot.mas", "formation.followerz", "bogus"])
def test_unknown_key_names_the_dotted_key(key):
    with pytest.raises(ConfigError, match=r"unknown key " + re.escape(key) + r"\b"):
        load_scenario(**{key: 1})


def test_unknown_key_in_a_mapping_names_the_dotted_key():
    with pytest.raises(ConfigError, match=r"unknown key reference\.turns\[0\]|unknown key reference\.turns.*agle|agle"):
        load_scenario({"reference": {"turns": [{"t0": 1, "duration": 1, "agle": 3}]}})
    with pytest.raises(ConfigError, match=r"unknown key effects\.nois\b"):
        load_scenario({"effects": {"nois": True}})


@pytest.mark.parametrize(
    "override,pattern",
    [
        ({"robot.mass": 0.0}, r"^robot\.mass: > 0"),
        ({"robot.mass": -5.0}, r"^robot\.mass: > 0"),
        ({"robot.inertia": 0.8}, r"^robot\.inertia: I - m d\^2 must be > 0"),  # 0.8 - 5 * 0.16 = 0
        ({"robot.mass": 20.0}, r"^robot\.inertia: I - m d\^2 must be > 0"),  # 3 - 20 * 0.16 < 0
        ({"robot.front_distance": 0.8}, r"^robot\.inertia: I - m d\^2"),
        ({"dt": 0.0}, r"^sim\.dt: in \(0, 0\.1\]"),
        ({"dt": -1e-3}, r"^sim\.dt: in \(0, 0\.1\]"),
        ({"dt": float("nan")}, r"^sim\.dt"),
        ({"max_cycles": 0}, r"^sim\.max_cycles: an integer in \[1, "),
        ({"physics_steps_per_action": 0}, r"^sim\.physics_steps_per_action: an integer in \[1, "),
        ({"robot.tau_max": 0.0}, r"^robot\.tau_max"),
        ({"robot.tau_max": 1e7}, r"^robot\.tau_max: in \(0, "),
        ({"effects.noise_velocity": -0.1}, r"^effects\.noise_velocity: >= 0"),
        ({"robot.com_offset": -0.1}, r"^robot\.com_offset: >= 0"),
        ({"formation.separation": 0}, r"^formation\.separation: > 0"),
        ({"formation.bearing_deg": 200}, r"^formation\.bearing_deg"),
        ({"action_mode": "force"}, r"^action\.mode: 'torque' or 'velocity'"),
        ({"noise": "no"}, r"^effects\.noise: true or false"),
        ({"max_cycles": 2.5}, r"^sim\.max_cycles: an integer"),
        ({"controlled": ["L", "X9"]}, r"^controlled: unknown robot 'X9'"),
        ({"controlled": []}, r"^controlled: at least one"),
        ({"robots": {"F9": {"mass": 1.0}}}, r"^robots: unknown robot 'F9'"),
        ({"robots": {"F1": {"mass": 20.0}}}, r"^robots: F1: I - m d\^2 must be > 0"),  # 3 - 3.2 < 0
        ({"robots": {"F1": {"mass": -1.0}}}, r"^robots\.F1\.mass: > 0"),
        ({"reference.v": 0.0}, r"^reference\.v: in \(0, 20\]"),
    ],
)
def test_out_of_range_values_name_the_field(override, pattern):
    with pytest.raises(ConfigError, match=pattern):
        load_scenario("paper_scenario1", **override)


def test_cycle_in_the_formation_names_the_robots():
    followers = [
        {"name": "F1", "leader": "F2", "separation": 2.0, "bearing_deg": 120.0},
        {"name": "F2", "leader": "F1", "separation": 2.0, "bearing_deg": -120.0},
    ]
    with pytest.raises(ConfigError, match=r"^formation\.followers: cycle .*F1.*F2|^formation\.followers: cycle .*F2.*F1"):
        load_scenario(**{"formation.preset": "custom", "formation.followers": followers})


def test_com_offset_switch_accepts_small_inertia():
    """With a > 0, Mbar = diag(m, I_c + m a^2) is positive definite whatever I - m d^2."""
    c = load_scenario(**{"robot.com_offset": 0.1, "robot.inertia": 0.5})
    assert c.robot.com_offset == 0.1


def test_aliases_and_dotted_overrides_take_effect_in_the_env(make_env):
    assert ALIASES["noise"] == "effects.noise" and ALIASES["dt"] == "sim.dt"
    env = make_env(noise=False, disturbance=False, friction=False, dt=0.002, max_cycles=7,
                   action_mode="velocity", **{"formation.separation": 1.5, "robot.tau_max": 4.0})
    c = env.config
    assert not c.effects.noise and not c.effects.disturbance and not c.effects.friction
    assert c.sim.dt == 0.002 and env.dt_control == 0.002 and c.sim.max_cycles == 7
    assert c.action.mode == "velocity"
    np.testing.assert_allclose(env.graph.separation[1:], 1.5)
    obs, infos = env.reset(seed=0)
    lay = env.observation_layout
    for a in env.agents[1:]:
        assert obs[a][lay["separation_d"]][0] == 1.5
        # noise off: the measured separation is the true one
        assert obs[a][lay["separation"]][0] == pytest.approx(1.5 - infos[a]["separation_error"], abs=1e-12)
    np.testing.assert_allclose(env.action_space("L").high, [c.action.v_max, c.action.omega_max])
    n = 0
    while env.agents:
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
        n += 1
    assert n == 7
    # a None alias value is ignored (keeps the scenario's value)
    assert load_scenario(noise=None).effects.noise is True


def test_friction_override_reaches_the_plant(make_env):
    env = make_env(friction=False)
    np.testing.assert_array_equal(env.core.params.mu, 0.0)
    env2 = make_env(**{"robots": {"F1": {"friction": [0.1, 0.2, 0.3, 0.4]}}})
    np.testing.assert_allclose(env2.core.params.mu[env2.robots.index("F1")], [0.1, 0.2, 0.3, 0.4])


def test_base_inheritance(tmp_path):
    child = tmp_path / "child.yaml"
    child.write_text(yaml.safe_dump({
        "base": "paper_scenario1",
        "name": "child",
        "effects": {"noise": False},
        "formation": {"n_followers": 3},
    }))
    c = load_scenario(str(child))
    p = load_scenario("paper_scenario1")
    assert c.name == "child" and not c.effects.noise
    assert c.effects.disturbance == p.effects.disturbance  # merged, not replaced
    assert c.formation.n_followers == 3 and c.formation.separation == p.formation.separation
    assert c.reference == p.reference and c.sim == p.sim
    # a chain: grandchild -> child.yaml (relative path) -> paper_scenario1
    grand = tmp_path / "grand.yaml"
    grand.write_text(yaml.safe_dump({"base": "child.yaml", "sim": {"max_cycles": 10}}))
    g = load_scenario(str(grand))
    assert g.sim.max_cycles == 10 and not g.effects.noise and g.formation.n_followers == 3
    # base in a mapping
    m = load_scenario({"base": "paper_scenario1", "effects": {"noise": False}})
    assert m.effects.disturbance and not m.effects.noise
    # shipped inheritance: paper_scenario2 is paper_scenario1 + obstacles, straight run
    s2 = load_scenario("paper_scenario2")
    assert s2.robot == p.robot and s2.reference.kind == "constant" and len(s2.obstacles.circles) > 0
    # circular inheritance is an error
    loop = tmp_path / "loop.yaml"
    loop.write_text(yaml.safe_dump({"base": str(loop)}))
    with pytest.raises(ConfigError, match="circular"):
        load_scenario(str(loop))


@pytest.mark.parametrize("name", available_scenarios())
def test_roundtrip_to_dict_load_scenario(name):
    c = load_scenario(name)
    d = to_dict(c)
    assert load_scenario(d) == c
    # the dict is plain data: it survives YAML
    assert load_scenario(yaml.safe_load(yaml.safe_dump(d))) == c
    # and a changed field does not compare equal
    d["sim"]["max_cycles"] += 1
    assert load_scenario(d) != c


def test_roundtrip_of_a_custom_scenario():
    c = load_scenario(
        "paper_scenario1",
        controlled=["L", "F2"],
        robots={"F3": {"mass": 4.0, "friction": [0.1, 0.2, 0.3, 0.4]}},
        **{"formation.preset": "custom", "formation.followers": [
            {"name": "F1", "leader": "L", "separation": 1.0, "bearing_deg": 150.0},
            {"name": "F2", "leader": "L", "separation": 1.0, "bearing_deg": -150.0},
            {"name": "F3", "leader": "F2", "separation": 1.0, "bearing_deg": 180.0},
        ], "reference.kind": "waypoints", "reference.waypoints": [[0, 0], [50, 0], [50, 50]],
           "reference.turn_duration": 1.0},
    )
    assert load_scenario(to_dict(c)) == c
    assert load_scenario(c) == c
    assert c.controlled == ("L", "F2") and c.formation.followers[2].bearing_deg == 180.0
    assert math.isclose(c.robots["F3"].mass, 4.0)


def test_unknown_scenario_lists_the_available_ones():
    with pytest.raises(ConfigError, match=r"unknown scenario 'paper_scenario9'.*paper_scenario1"):
        load_scenario("paper_scenario9")
    with pytest.raises(ConfigError, match="no such file"):
        load_scenario("/nonexistent/dir/x.yaml")
