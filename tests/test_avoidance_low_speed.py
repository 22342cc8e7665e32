"""Issue 11: ``nn_rise/stabilised`` diverged at 1-3 m/s whenever the scenario had an
obstacle (even 200 m away). Cause and fix: the ``stabilised`` variant's docstring
(:class:`rise_formation_env.controllers.policies.NNRISEPolicy`)."""

import pytest

import rise_formation_env as rfe

#: Scenario II at 2 m/s with one far obstacle (the avoidance is on, robots count as obstacles)
FAR = {"base": "paper_scenario2", "name": "far_obstacle", "sim": {"max_cycles": 1500},
       "reference": {"kind": "constant", "v": 2.0, "omega": 0.0},
       "obstacles": {"circles": [{"center": [200.0, 0.0], "radius": 0.5}]}}
SEED = 20  # diverges at 1.21 s without the fix (ziggurat noise stream; seeds 3 and 14 did with earlier streams)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_far_obstacle_low_speed_does_not_diverge(backend):
    r = rfe.evaluate("nn_rise", FAR, seeds=[SEED], variant="stabilised", params={"backend": backend},
                     keep_histories=False)
    assert r.diverged["count"] == 0, r.diverged
    assert r.collisions["total"] == 0


def test_unbounded_shift_rate_reproduces_the_divergence():
    # the bound off (the behaviour before the fix): the same run diverges
    r = rfe.evaluate("nn_rise", FAR, seeds=[SEED], variant="stabilised", params={"shift_rate_speed": 1e6},
                     keep_histories=False)
    assert r.diverged["count"] == 1
    assert r.diverged["per_seed"][0]["time_s"] < 1.5

