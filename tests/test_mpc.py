"""The model-predictive reference controller (``controllers.make("mpc", env)``, the ``mpc`` extra):
a single obstacle on the follower's lane (feasible, clearance kept, solve times recorded), closed-loop
convergence of a straight-line formation, parameter errors, and the message naming the missing extra."""

from __future__ import annotations

import builtins
import math

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers

HAVE_OSQP = True
try:  # the extra
    import osqp  # noqa: F401
except ImportError:  # pragma: no cover
    HAVE_OSQP = False

needs_osqp = pytest.mark.skipif(not HAVE_OSQP, reason='needs the mpc extra: pip install "rise-formation-env[mpc]"')


def _scenario(circles=(), seconds=4.0, **extra):
    """The paper's wedge cut to its first follower (F1 at L_d = 2 m, Psi_d = +120 deg: lane y ~ +1.73 m),
    straight reference at 5 m/s, noise and disturbances off (what is checked is the planner, not the noise)."""
    cfg = {
        "name": "mpc_test",
        "base": "paper_scenario1",
        "sim": {"max_cycles": int(round(seconds / 0.001))},
        "effects": {"noise": False, "disturbance": False},
        "formation": {"preset": "wedge", "n_followers": 1},
        "reference": {"kind": "constant", "v": 5.0, "omega": 0.0},
        "termination": {"on_collision": False},
        "obstacles": {"robots_as_obstacles": True, "sensing_range": 5.0, "circles": list(circles)},
    }
    cfg.update(extra)
    return cfg


def _run(env, pol, seed=0):
    obs, infos = env.reset(seed=seed)
    pol.reset(seed=seed)
    rows = []
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        rows.append({k: float(np.asarray(infos["F1"][k]).reshape(-1)[0])
                     for k in ("separation_error", "bearing_error", "clearance_obstacles", "clearance_robots")})
        assert not infos["F1"].get("diverged", False)
    return rows


def test_missing_extra_names_it(monkeypatch):
    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "osqp" or name.startswith("osqp."):
            raise ImportError("No module named 'osqp'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)
    env = rfe.parallel_env(_scenario(seconds=0.01))
    with pytest.raises(ImportError, match=r'pip install "rise-formation-env\[mpc\]"'):
        controllers.make("mpc", env)


def test_registered_with_named_parameter_errors():
    assert "mpc" in controllers.available()
    merged = controllers.validate_controller("mpc", "paper", {"horizon": 10, "dt": 0.02})
    assert merged["horizon"] == 10 and merged["k_s"] == 100.0 and merged["avoidance"] is None
    for params, field in (({"horizon": 1}, "horizon"), ({"horizon": 2.5}, "horizon"), ({"dt": 0.0}, "dt"),
                          ({"dt": 2.0}, "dt"), ({"w_position": -1.0}, "w_position"),
                          ({"clearance": float("nan")}, "clearance"), ({"avoidance": "paper"}, "avoidance"),
                          ({"mpc_v_min": 20.0}, "mpc_v_min")):
        with pytest.raises(ValueError, match=rf"params\.{field}"):
            controllers.validate_controller("mpc", "paper", params)


@needs_osqp
def test_dt_must_be_whole_control_samples():
    env = rfe.parallel_env(_scenario(seconds=0.01))
    with pytest.raises(ValueError, match=r"mpc: dt: a whole number"):
        controllers.make("mpc", env, dt=0.0305)


@needs_osqp
def test_single_obstacle_feasible_clearance_kept_solve_times_recorded():
    """A 0.5 m circle centred on F1's lane 12 m ahead (the leader passes 1.25 m from its edge). Without
    avoidance F1's disc would run through it (its lane is inside the circle); the MPC goes round it with
    the clearance margin, every QP solved. Tolerance 0.05 m: the half-plane is imposed at the MPC steps
    (50 ms apart, 0.25 m of travel at 5 m/s) on the linearised heading, and the inner loop tracks the held
    command with a lag."""
    margin = 0.3
    env = rfe.parallel_env(_scenario(circles=[{"center": [12.0, 1.75], "radius": 0.5}], seconds=4.0))
    pol = controllers.make("mpc", env, clearance=margin)
    rows = _run(env, pol)
    clear = min(r["clearance_obstacles"] for r in rows)
    assert clear >= margin - 0.05, clear
    st = pol.stats
    assert st["solves"] == math.ceil(4.0 / 0.05)  # one follower, one QP per 50 ms
    assert st["failures"] == 0, st["failures_by_kind"]
    assert st["qp_time_mean_s"] > 0 and st["qp_time_max_s"] >= st["qp_time_mean_s"]
    assert st["sample_time_max_s"] > 0 and st["samples"] == st["solves"]
    assert st["sample_time_mean_s"] <= st["sample_time_max_s"] and st["sample_time_p95_s"] <= st["sample_time_max_s"]
    assert 0 < st["sample_cpu_time_mean_s"] and st["qp_time_p95_s"] <= st["qp_time_max_s"]
    # it passed the obstacle and came back to its slot
    assert abs(rows[-1]["separation_error"]) < 0.3 and abs(rows[-1]["bearing_error"]) < 0.15


@needs_osqp
def test_straight_line_formation_converges():
    """No obstacles, straight reference, F1 started up to 0.2 m off its slot (init.offset): the separation
    and bearing errors of the last 0.5 s are below 2 cm and 0.01 rad -- with a slot reached the MPC's
    optimum is to hold it (cost 0), so only the plan's discretisation and the inner loop's tracking remain;
    the start is larger than that by an order of magnitude."""
    env = rfe.parallel_env(_scenario(seconds=3.0, init={"offset": 0.2}))
    pol = controllers.make("mpc", env)
    rows = _run(env, pol, seed=3)
    tail = rows[-500:]
    assert max(abs(r["separation_error"]) for r in tail) < 0.02
    assert max(abs(r["bearing_error"]) for r in tail) < 0.01
    start = max(abs(r["separation_error"]) + abs(r["bearing_error"]) for r in rows[:20])
    assert start > 0.05  # the check is not trivially met from the start
    assert pol.stats["failures"] == 0


@needs_osqp
def test_same_seed_same_trajectory():
    env = rfe.parallel_env(_scenario(circles=[{"center": [6.0, 1.75], "radius": 0.4}], seconds=0.6))
    pol = controllers.make("mpc", env)
    a, b = _run(env, pol, seed=1), _run(env, pol, seed=1)
    assert a == b
