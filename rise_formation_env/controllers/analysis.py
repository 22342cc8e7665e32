"""Why the printed NN/RISE laws diverge: linear analysis and closed-loop runs.

``python -m rise_formation_env.controllers.analysis`` prints

1. the poles of the linearised follower heading loop -- eq. (8), the angular
   row of (10), (9) for ``e_2``, and the RISE term (21) as the PI law
   ``τ̄_2 = (k_s+1) e_5 + (k_s+1) α ∫ e_5`` on ``M̄_22 ω̇ = τ̄_2`` (NN output,
   ``sgn`` term and friction left out) -- for the Section IV gains, and the
   ``α`` at which they cross into the right half plane;
2. one closed-loop run per controller/variant on a scenario (time to
   divergence, per-follower errors, peak wheel torque).

Not used by the policies; it is the evidence behind the variants' docstrings.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from . import laws

__all__ = ["heading_loop_matrix", "heading_loop_poles", "critical_alpha", "closed_loop_summary", "main"]


def heading_loop_matrix(
    alpha: float,
    k_s: float = 35.0,
    v_i: float = 5.0,
    d: float = 0.4,
    k2: float = 5.0,
    k3: float = 16.5,
    M22: float = 2.2,
) -> np.ndarray:
    """State matrix of the linearised follower heading loop (straight leader).

    State ``x = (e_2, θ_j, θ_jr, ω_j, z)`` with the leader heading 0, ``ω_i = 0``:
    ``ė_2 = -v_i θ_j - d ω_j`` (9), ``θ̇_jr = (-v_i θ_jr + k2 e_2)/d`` (8),
    ``ω_c = (-v_i θ_jr + k2 e_2 + k3 (θ_jr - θ_j))/d`` (10),
    ``M̄_22 ω̇_j = (k_s+1)(ω_c - ω_j) + z``, ``ż = (k_s+1) α (ω_c - ω_j)`` (21).
    """
    kp, ki = k_s + 1.0, (k_s + 1.0) * alpha
    # rows: de2, dth, dthr, dw, dz ; columns: e2, th, thr, w, z
    wc = np.array([k2 / d, -k3 / d, (k3 - v_i) / d, 0.0, 0.0])
    ec = wc - np.array([0.0, 0.0, 0.0, 1.0, 0.0])
    A = np.zeros((5, 5))
    A[0] = [0.0, -v_i, 0.0, -d, 0.0]
    A[1] = [0.0, 0.0, 0.0, 1.0, 0.0]
    A[2] = [k2 / d, 0.0, -v_i / d, 0.0, 0.0]
    A[3] = (kp * ec + np.array([0.0, 0.0, 0.0, 0.0, 1.0])) / M22
    A[4] = ki * ec
    return A


def heading_loop_poles(alpha: float, **kw: float) -> np.ndarray:
    """Eigenvalues of :func:`heading_loop_matrix` (rad/s)."""
    return np.linalg.eigvals(heading_loop_matrix(alpha, **kw))


def critical_alpha(lo: float = 0.1, hi: float = 1e4, **kw: float) -> float:
    """Smallest ``α`` at which the heading loop becomes unstable (bisection)."""
    if np.max(heading_loop_poles(hi, **kw).real) < 0:
        return float("inf")
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if np.max(heading_loop_poles(mid, **kw).real) < 0:
            lo = mid
        else:
            hi = mid
    return lo


def closed_loop_summary(
    scenario: str, name: str, variant: str, T: float, seed: int = 0, overrides: dict | None = None,
    **params: Any,
) -> dict[str, Any]:
    """Run one episode of ``name/variant`` and summarise it.

    Returns a dict with ``t_end``, ``diverged``, ``cause``, per-follower
    ``err0`` / ``err_last_half_mean`` / ``err_last_half_max``
    (``|L_d - L| + |wrap(Ψ_d - Ψ)|``, true geometry), the leader's mean
    reference error, ``tau_peak`` per robot and the saturated fraction.
    """
    import rise_formation_env as rfe
    from . import make

    over = dict(overrides or {})
    env = rfe.parallel_env(scenario, max_cycles=int(round(T / 0.001)), **over)
    pol = make(name, env, variant=variant, **params)
    obs, infos = env.reset(seed=seed)
    pol.reset(seed=seed)
    agents = list(env.possible_agents)
    fol = [a for a in agents if a != agents[0]]

    def ferr(inf):
        return [abs(inf[a]["separation_error"]) + abs(inf[a]["bearing_error"]) for a in fol]

    err0 = ferr(infos)
    errs, lead, taus, sats, ts = [], [], [], [], []
    last = infos
    t0 = time.time()
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        if not infos:
            break
        last = infos
        ts.append(infos[agents[0]]["t"])
        errs.append(ferr(infos))
        re = infos[agents[0]]["ref_error"]
        lead.append(float(np.hypot(re[0], re[1]) + abs(re[2])))
        taus.append([float(np.max(np.abs(infos[a]["tau"]))) for a in agents])
        sats.append([infos[a]["saturated"] for a in agents])
    errs, lead, taus, sats, ts = map(np.asarray, (errs, lead, taus, sats, ts))
    h = ts >= ts[-1] / 2
    i = last[agents[0]]
    return {
        "scenario": scenario, "controller": f"{name}/{variant}", "params": params, "overrides": over,
        "t_end": float(ts[-1]), "diverged": bool(i["diverged"]), "cause": i["divergence_cause"],
        "collision": any(bool(last[a]["collision"]) for a in last),
        "followers": fol, "err0": np.round(err0, 4).tolist(),
        "err_last_half_mean": np.round(errs[h].mean(0), 4).tolist(),
        "err_last_half_max": np.round(errs[h].max(0), 4).tolist(),
        "leader_err_mean": round(float(lead[h].mean()), 5),
        "tau_peak": np.round(taus.max(0), 1).tolist(), "saturated_frac": np.round(sats.mean(0), 3).tolist(),
        "wall_s": round(time.time() - t0, 1),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_scenario1_ideal")
    ap.add_argument("--T", type=float, default=10.0, help="episode length, s")
    ap.add_argument("--tau-max", type=float, default=None, help="override robot.tau_max (N m)")
    ap.add_argument("--runs", nargs="*", default=["nn_rise/paper", "nn_rise/constant_alpha", "nn_rise/stabilised",
                                                    "nn_rise/stabilised_high_gain", "nn/paper", "computed_torque/paper"])
    a = ap.parse_args(argv)
    print("alpha(t) of Section IV at zero error:", float(laws.alpha_gain(0.0, 0.0, 0.0)))
    for a_ in (5.0, 16.0, 16.5, 20.0):
        p = heading_loop_poles(a_)
        osc = p[np.abs(p.imag) > 1e-6]
        print(f"heading loop, k_s=35, alpha={a_:5.1f}: oscillatory poles {np.round(osc[:1], 2)}, "
              f"max Re {np.max(p.real):+.3f}")
    for ks in (35.0, 60.0, 100.0):
        print(f"critical alpha for k_s={ks:5.1f}: {critical_alpha(k_s=ks):.2f}")
    over = {} if a.tau_max is None else {"robot.tau_max": a.tau_max}
    for r in a.runs:
        name, variant = r.split("/")
        print(closed_loop_summary(a.scenario, name, variant, a.T, overrides=over))


if __name__ == "__main__":  # pragma: no cover
    main()
