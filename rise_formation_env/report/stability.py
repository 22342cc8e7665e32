"""Why the printed NN/RISE laws diverge: linear analysis and closed-loop runs.

``python -m rise_formation_env.report.stability`` prints

1. the poles of the linearised follower heading loop -- eq. (8), the angular
   row of (10), (9) for ``e_2``, and the RISE term (21) as the PI law
   ``τ̄_2 = (k_s+1) e_5 + (k_s+1) α ∫ e_5`` on ``M̄_22 ω̇ = τ̄_2`` (NN output,
   ``sgn`` term and friction left out) -- for the Section IV gains, and the
   ``α`` at which they cross into the right half plane; the same loop as the
   simulation runs it, sampled with a sample-and-hold torque and the
   controller's states integrated by forward Euler at the control step
   (:func:`sampled_heading_loop_matrix`), and its critical ``α``; the damping
   ratio of the heading mode (:func:`heading_mode_damping`);
2. one closed-loop run per controller/variant on a scenario (time to
   divergence, per-follower errors, peak wheel torque).

``python -m rise_formation_env.report.stability --scenario2`` instead runs
Scenario II (``paper_scenario2``) for several seeds at once (batched env), with
the scenario's noise and disturbances and without them, and prints per seed the
least clearance to obstacles and between robots, divergence, and the followers'
errors at the end (:func:`scenario2_summary`), for the stabilised avoidance and
for the printed law (37)-(46).

Not used by the policies; it is the evidence behind the variants' docstrings.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import astuple, dataclass
from typing import Any

import numpy as np

from ..controllers import laws

__all__ = [
    "HeadingLoop",
    "heading_loop_matrix",
    "heading_loop_poles",
    "critical_alpha",
    "sampled_heading_loop_matrix",
    "heading_mode_damping",
    "closed_loop_summary",
    "scenario2_summary",
    "SCENARIO2_RUNS",
    "main",
]


@dataclass(frozen=True)
class HeadingLoop:
    """The linearisation point and gains of the follower heading loop (the Section IV values):
    the NN/RISE gain ``k_s``, the leader speed ``v_i`` (m/s), the front-point offset ``d`` (m), the
    kinematic gains ``k2``, ``k3`` of (10) and the inertia entry ``M̄_22`` (kg m^2) of (3)."""

    k_s: float = 35.0
    v_i: float = 5.0
    d: float = 0.4
    k2: float = 5.0
    k3: float = 16.5
    M22: float = 2.2


def heading_loop_matrix(alpha: float, **loop: float) -> np.ndarray:
    """State matrix of the linearised follower heading loop (straight leader).

    State ``x = (e_2, θ_j, θ_jr, ω_j, z)`` with the leader heading 0, ``ω_i = 0``:
    ``ė_2 = -v_i θ_j - d ω_j`` (9), ``θ̇_jr = (-v_i θ_jr + k2 e_2)/d`` (8),
    ``ω_c = (-v_i θ_jr + k2 e_2 + k3 (θ_jr - θ_j))/d`` (10),
    ``M̄_22 ω̇_j = (k_s+1)(ω_c - ω_j) + z``, ``ż = (k_s+1) α (ω_c - ω_j)`` (21);
    ``loop``: fields of :class:`HeadingLoop` that differ from the Section IV values.
    """
    k_s, v_i, d, k2, k3, M22 = astuple(HeadingLoop(**loop))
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


def _expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices, double precision)."""
    n = max(0, int(np.ceil(np.log2(max(np.linalg.norm(M, 1), 1e-300)))) + 1)
    A = M / 2.0**n
    E, term = np.eye(len(M)), np.eye(len(M))
    for k in range(1, 20):
        term = term @ A / k
        E = E + term
    for _ in range(n):
        E = E @ E
    return E


def sampled_heading_loop_matrix(alpha: float, dt: float = 0.001, **loop: float) -> np.ndarray:
    """Transition matrix over one control step ``dt`` (s) of the heading loop of
    :func:`heading_loop_matrix` as the simulation runs it.

    State ``x_k = (e_2, θ_j, ω_j, θ_jr, z)`` at sample ``k``. The plant
    (``ė_2 = -v_i θ_j - d ω_j`` (9), ``θ̇_j = ω_j``, ``M̄_22 ω̇_j = τ̄_2``) is
    exact over the step with the torque held (sample and hold); the
    controller computes ``ω_c`` (10) and ``τ̄_2 = (k_s+1)(ω_c - ω_j) + z`` from
    the sampled state and integrates ``θ_jr`` (8) and the RISE integral
    ``z`` (21) by forward Euler, as the policies do. Stable iff every
    eigenvalue lies inside the unit circle. ``loop`` as in :func:`heading_loop_matrix`.
    """
    k_s, v_i, d, k2, k3, M22 = astuple(HeadingLoop(**loop))
    kp, ki = k_s + 1.0, (k_s + 1.0) * alpha
    Ap = np.array([[0.0, -v_i, -d], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    Bp = np.array([0.0, 0.0, 1.0 / M22])
    aug = np.zeros((4, 4))
    aug[:3, :3], aug[:3, 3] = Ap, Bp
    E = _expm(aug * dt)
    Ad, Bd = E[:3, :3], E[:3, 3]
    wc = np.array([k2 / d, -k3 / d, 0.0, (k3 - v_i) / d, 0.0])
    ec = wc - np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    tau = kp * ec + np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    A = np.zeros((5, 5))
    A[:3, :3] = Ad
    A[:3] += np.outer(Bd, tau)
    A[3] = [dt * k2 / d, 0.0, 0.0, 1.0 - dt * v_i / d, 0.0]
    A[4] = dt * ki * ec
    A[4, 4] += 1.0
    return A


def heading_mode_damping(alpha: float, **kw: float) -> float:
    """Damping ratio ``ζ = -Re p / |p|`` of the least damped oscillatory pole pair of
    :func:`heading_loop_matrix` (negative when it is unstable)."""
    p = heading_loop_poles(alpha, **kw)
    osc = p[np.abs(p.imag) > 1e-9]
    if not len(osc):
        return float("nan")
    q = osc[np.argmax(osc.real)]
    return float(-q.real / abs(q))


def critical_alpha(lo: float = 0.1, hi: float = 1e4, dt: float | None = None, **kw: float) -> float:
    """Smallest ``α`` at which the heading loop becomes unstable (bisection).

    ``dt=None``: the continuous-time loop (:func:`heading_loop_matrix`, a pole
    crosses into the right half plane); ``dt`` (s): the sampled loop of
    :func:`sampled_heading_loop_matrix` (an eigenvalue leaves the unit circle).
    """
    def stable(a: float) -> bool:
        if dt is None:
            return bool(np.max(heading_loop_poles(a, **kw).real) < 0)
        return bool(np.max(np.abs(np.linalg.eigvals(sampled_heading_loop_matrix(a, dt, **kw)))) < 1.0)

    if stable(hi):
        return float("inf")
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if stable(mid):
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
    from ..controllers import make
    from ..envs.parallel_env import parallel_env

    over = dict(overrides or {})
    env = parallel_env(scenario, max_cycles=int(round(T / 0.001)), **over)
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


#: default runs of ``--scenario2``: ``name/variant`` or ``name/variant:key=value,...``
SCENARIO2_RUNS = (
    "nn_rise/stabilised_high_gain",
    "nn_rise/stabilised",
    "nn/stabilised_high_gain",
    "nn/stabilised",
    "computed_torque/stabilised",
    "computed_torque/paper",
    "nn_rise/stabilised_high_gain:avoidance=paper",
)


def _parse_run(spec: str) -> tuple[str, str, dict[str, Any]]:
    head, _, tail = spec.partition(":")
    name, variant = head.split("/")
    params: dict[str, Any] = {}
    for kv in filter(None, tail.split(",")):
        k, v = kv.split("=")
        try:
            params[k] = float(v)
        except ValueError:
            params[k] = None if v == "None" else v
    return name, variant, params


def scenario2_summary(
    name: str, variant: str, seeds: tuple[int, ...] = (0, 1, 2, 3, 4), noise: bool = True, T: float = 20.0,
    scenario: str = "paper_scenario2", overrides: dict | None = None, **params: Any,
) -> dict[str, Any]:
    """Run ``name/variant`` on Scenario II for ``seeds`` in one batched env.

    ``noise=False`` switches sensor noise and disturbances off (the scenario
    file has both on). Environment ``k`` is seeded ``seeds[k]`` (bit-identical
    to a ParallelEnv reset with that seed) and so is the policy. Per seed:
    ``clear_obstacles`` / ``clear_robots`` = least clearance (m, disc edge to
    obstacle edge / between discs, true geometry) over the run and the robot
    and time where the obstacle one occurred, ``collision`` (any clearance
    <= 0), ``diverged`` with the time and cause, ``err_end`` = the largest
    follower error ``|L_d - L| + |wrap(Ψ_d - Ψ)|`` over the last second, and
    ``t_end``.
    """
    from ..envs import vector

    from ..controllers import make

    over = dict(overrides or {})
    if not noise:
        over.update(noise=False, disturbance=False)
    E = len(seeds)
    venv = vector.make(scenario, num_envs=E, max_cycles=int(round(T / 0.001)), **over)
    pol = make(name, venv, variant=variant, **params)
    obs, _ = venv.reset(seed=list(seeds))
    pol.reset_batch(np.ones(E, dtype=bool), list(seeds), num_envs=E)
    agents = list(venv.agents)
    fol = np.array([a != agents[0] for a in agents])
    n_steps = int(round(T / venv.dt_control))
    co = np.full((E, len(agents)), np.inf)
    cr = np.full(E, np.inf)
    t_co = np.zeros((E, len(agents)))
    alive = np.ones(E, dtype=bool)
    t_end = np.full(E, T)
    div_t = np.full(E, np.nan)
    cause: list[str | None] = [None] * E
    err_end = np.zeros(E)
    t0 = time.time()
    for _ in range(n_steps):
        obs, _, term, trunc, infos = venv.step(pol.act_batch(obs))
        bi = vector.batch_infos(infos)
        t = bi["t"]
        c_o = np.where(alive[:, None], bi["clearance_obstacles"], np.inf)
        t_co = np.where(c_o < co, t[:, None], t_co)
        co = np.minimum(co, c_o)
        cr = np.minimum(cr, np.where(alive, np.min(bi["clearance_robots"], axis=1), np.inf))
        err = np.abs(bi["separation_error"]) + np.abs(bi["bearing_error"])
        late = alive & (t > T - 1.0 + 1e-9)
        err_end = np.where(late, np.maximum(err_end, np.max(err[:, fol], axis=1)), err_end)
        new_div = alive & bi["diverged"]
        for e in np.flatnonzero(new_div):
            div_t[e] = float(t[e])
            cause[e] = str(bi["divergence_cause"][e])
        done = term[:, 0] | trunc[:, 0]
        t_end = np.where(alive & done, t, t_end)
        alive &= ~done
        if not alive.any():
            break
    worst = np.argmin(co, axis=1)
    clear_o = co[np.arange(E), worst]
    return {
        "scenario": scenario, "controller": f"{name}/{variant}", "params": params, "noise": noise,
        "seeds": list(seeds),
        "clear_obstacles": np.round(clear_o, 3).tolist(),
        "at": [(agents[int(k)], round(float(t_co[e, k]), 2)) for e, k in enumerate(worst)],
        "clear_robots": np.round(cr, 3).tolist(),
        "collision": ((clear_o <= 0.0) | (cr <= 0.0)).tolist(),
        "diverged": [c is not None for c in cause],
        "divergence": [None if c is None else (round(float(div_t[e]), 3), c) for e, c in enumerate(cause)],
        "err_end": np.round(np.where(np.isnan(div_t), err_end, np.nan), 3).tolist(),
        "t_end": np.round(t_end, 3).tolist(),
        "wall_s": round(time.time() - t0, 1),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_scenario1_ideal")
    ap.add_argument("--T", type=float, default=10.0, help="episode length, s")
    ap.add_argument("--tau-max", type=float, default=None, help="override robot.tau_max (N m)")
    ap.add_argument("--runs", nargs="*", default=None,
                    help="name/variant[:key=value,...] (defaults differ with --scenario2)")
    ap.add_argument("--scenario2", action="store_true",
                    help="Scenario II obstacle runs, noise on and off, batched over --seeds")
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3, 4])
    a = ap.parse_args(argv)
    if a.scenario2:
        for r in a.runs or SCENARIO2_RUNS:
            name, variant, params = _parse_run(r)
            for noise in (True, False):
                print(scenario2_summary(name, variant, tuple(a.seeds), noise=noise, **params), flush=True)
        return
    if a.runs is None:
        a.runs = ["nn_rise/paper", "nn_rise/constant_alpha", "nn_rise/stabilised", "nn_rise/stabilised_high_gain",
                  "nn/paper", "computed_torque/paper"]
    print("alpha(t) of Section IV at zero error:", float(laws.alpha_gain(0.0, 0.0, 0.0)))
    for a_ in (5.0, 16.0, 16.5, 20.0):
        p = heading_loop_poles(a_)
        osc = p[np.abs(p.imag) > 1e-6]
        print(f"heading loop, k_s=35, alpha={a_:5.1f}: oscillatory poles {np.round(osc[:1], 2)}, "
              f"max Re {np.max(p.real):+.3f}")
    for ks in (35.0, 60.0, 100.0):
        print(f"critical alpha for k_s={ks:5.1f}: {critical_alpha(k_s=ks):.2f} (continuous time), "
              f"{critical_alpha(dt=0.001, k_s=ks):.2f} (sampled at 1 ms, torque held)")
    for a_ in (5.0, 10.0, 15.0):
        print(f"heading-mode damping ratio, k_s=35, alpha={a_:5.1f}: {heading_mode_damping(a_):.3f}")
    over = {} if a.tau_max is None else {"robot.tau_max": a.tau_max}
    for r in a.runs:
        name, variant = r.split("/")
        print(closed_loop_summary(a.scenario, name, variant, a.T, overrides=over))


if __name__ == "__main__":  # pragma: no cover
    main()
