"""Fused reference rollouts: built-in policies run inside the compiled step.

When only the package's reference policies drive the robots (``rise-formation
evaluate``, :func:`rise_formation_env.bench.evaluation.evaluate` with one seed, the
robots that are not agents -- e.g. the leader in ``rl_followers`` -- driven by
the env's built-in policy), one Python call runs many control samples:
a compiled driver (:func:`_drive`) loops

    policy kernel (:mod:`rise_formation_env.controllers.sample_kernel`, per driven group)
    -> env step kernel (:mod:`rise_formation_env.sim.step_kernel`)
    -> recording of what the evaluation needs into preallocated arrays

until the episode ends or a chunk of samples is done. The result equals the
``env.step`` loop of ``evaluation.record_episodes`` (same kernels on the same
inputs, actions rounded to float32 as the policies hand them to the env):
``tests/test_rollout.py`` checks the histories, metrics and the termination
step against that loop.

Only the numba backends fuse (env core and every policy involved); anything
else (numpy backends, a render mode, a policy that is not one of the
package's) is named by :func:`supports` and runs the ordinary loop.

The env side is reached through its published entry points only
(:func:`rise_formation_env.sim.step_kernel.step_envs`, ``core.kernel_state()``,
``core.kernel_params()``, ``core.new_raw()``, ``core.last_raw``, the face's
``builtin_policy()`` and ``finish_raw()``, which ends a step as ``env.step``
does: the core adopts the outputs, a diverging sample keeps the state before it,
the episode ends); the policy side through ``policy.kernel`` and
:func:`rise_formation_env.controllers.sample_kernel.sample_env`.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..sim import elementwise as _elementwise
from ..sim import formation as _formation
from ..sim import step_kernel as _env_kernels
from ..sim import layouts as _layouts
from ..controllers import sample_kernel as _pol_kernels
from ..controllers import laws as _laws
from ..controllers.policies import FormationPolicy
from .metrics import EpisodeHistory

__all__ = ["supports", "run_episode"]

# rows of RawStep.fr (ints: numba constants)
_F_SEP, _F_BRG, _F_COBS, _F_CROB = (_layouts.FR.at.SEPARATION_ERROR, _layouts.FR.at.BEARING_ERROR,
                                    _layouts.FR.at.CLEARANCE_OBSTACLES, _layouts.FR.at.CLEARANCE_ROBOTS)

if _env_kernels.HAVE_NUMBA:
    from ..sim.numba_cache import cached_njit

    # the driver's cache embeds the kernels it calls: keyed on every source they compile in
    # (the env kernel's equation modules, _DEPENDS, are listed by hand here as in step_kernel.py)
    from ..sim import dynamics as _dyn, layouts as _lay, obstacles as _obs, reference as _ref, rng as _rng

    _jit = cached_njit(depends=(_env_kernels, _pol_kernels, _laws, _elementwise, _formation, _dyn, _lay,
                                _obs, _ref, _rng), error_model="numpy")
else:  # pragma: no cover
    def _jit(f):
        return f


@_jit
def _policy_into(obs, idx, S, B, P, I, buf, out, act):
    """Run one policy kernel on the rows ``idx`` of ``obs (1, N, D)``; its float32 actions into ``act``."""
    K = idx.shape[0]
    if K == 0:
        return
    for k in range(K):
        for j in range(obs.shape[2]):
            buf[0, k, j] = obs[0, idx[k], j]
    _pol_kernels.sample_env(buf, S, B, P, I, out, 0)
    for k in range(K):
        act[0, idx[k], 0] = np.float64(out[0, k, 0])
        act[0, idx[k], 1] = np.float64(out[0, k, 1])


@_jit
def _drive(n_max, n0, cols, act, ga, gb, state, params, out, prev, records):
    """Up to ``n_max`` control samples: policy groups ``ga``, ``gb`` (:meth:`_Group.tuple`) -> env step
    (:func:`rise_formation_env.sim.step_kernel.step_envs`) -> rows ``n0 + 1 ...`` of ``records``. Returns the
    number of samples taken (it stops after the sample that ends the episode)."""
    obs, reward, fr, br, pose, velo, tauo, tarr, referr, be, cause = out
    prev_pose, prev_vel, prev_fr = prev
    r_t, r_ref, r_sep, r_brg, r_cobs, r_crob, r_coll, r_sat, r_tau, r_pose = records
    ia, Sa, Ba, Pa, Ia, bufa, outa = ga
    ib, Sb, Bb, Pb, Ib, bufb, outb = gb
    n = 0
    while n < n_max:
        _policy_into(obs, ia, Sa, Ba, Pa, Ia, bufa, outa, act)
        _policy_into(obs, ib, Sb, Bb, Pb, Ib, bufb, outb, act)
        for j in range(pose.shape[1]):  # the last finite state, for a diverging sample
            for c in range(3):
                prev_pose[0, j, c] = pose[0, j, c]
            prev_vel[0, j, 0] = velo[0, j, 0]
            prev_vel[0, j, 1] = velo[0, j, 1]
            for f in range(fr.shape[0]):
                prev_fr[f, 0, j] = fr[f, 0, j]
        _env_kernels.step_envs(act, state, params, out)
        n += 1
        r = n0 + n
        r_t[r] = tarr[0]
        r_ref[r, 0] = referr[0, 0]
        r_ref[r, 1] = referr[0, 1]
        r_ref[r, 2] = referr[0, 2]
        for i in range(cols.shape[0]):
            j = cols[i]
            r_sep[r, i] = fr[_F_SEP, 0, j]
            r_brg[r, i] = fr[_F_BRG, 0, j]
            r_cobs[r, i] = fr[_F_COBS, 0, j]
            r_crob[r, i] = fr[_F_CROB, 0, j]
            r_coll[r, i] = br[0, 0, j]
            r_sat[r, i] = br[1, 0, j]
            r_tau[r, i, 0] = tauo[0, j, 0]
            r_tau[r, i, 1] = tauo[0, j, 1]
            for c in range(3):
                r_pose[r, i, c] = pose[0, j, c]
        if be[0, 0] or be[1, 0] or be[2, 0]:
            break
    return n


class _Group:
    """One policy kernel and the robot indices it drives (an empty group: K = 0)."""

    def __init__(self, policy: Any | None, D: int):
        if policy is None:
            self.idx = np.zeros(0, dtype=np.int64)
            pk = None
        else:
            self.idx = np.ascontiguousarray(policy.index, dtype=np.int64)
            pk = policy.kernel
        K = len(self.idx)
        if pk is None:  # a dummy of the right types, never run (K = 0)
            self.args = (np.zeros((1, 0, 1)), np.zeros((1, 1), dtype=bool), np.zeros(1), np.zeros(1, dtype=np.int64))
        else:
            self.args = (pk.S, pk.B, pk.P, pk.I)
        self.buf = np.zeros((1, K, D))
        self.out = np.zeros((1, K, 2), dtype=np.float32)

    def tuple(self) -> tuple:
        return (self.idx, *self.args, self.buf, self.out)


def supports(env: Any, policy: Any) -> str | None:
    """Why ``policy`` on ``env`` cannot run fused (``None``: it can)."""
    core = getattr(env, "core", None)
    if core is None or getattr(core, "num_envs", None) != 1 or not hasattr(env, "finish_raw"):
        return "not a single ParallelEnv of this package"
    if core.backend != "numba":
        return "the env core runs on numpy"
    if core.obs_layout.n != _layouts.OBS.n:  # e.g. obstacles.sensing k_nearest: core._sense_extra, not in the kernel
        return "optional observation fields (obstacles.sensing: k_nearest) are filled outside the env kernel"
    if getattr(env, "render_mode", None) is not None:
        return "a render mode is set"
    if not isinstance(policy, FormationPolicy) or policy.kernel is None or policy.backend != "numba":
        return "the policy is not one of the package's reference policies on numba"
    if tuple(policy.agents) != tuple(env.possible_agents):
        return "the policy does not drive exactly the env's agents"
    if getattr(policy, "_normalize_out", False):  # the kernels step physical commands, the face maps [-1, 1]
        return "the env's actions are normalised (action.normalize): the fused step takes physical commands"
    b = env.builtin_policy()
    if b is not None:
        if b.kernel is None or b.backend != "numba":
            return "the env's built-in policy does not run on numba"
    return None


def _reset_row(infos: dict, agents: list[str], root: str | None) -> tuple:
    rows = [infos[a] for a in agents]
    ref = infos[root]["ref_error"] if root is not None and root in infos else np.zeros(3)
    return (rows[0]["t"], ref, [i["separation_error"] for i in rows], [i["bearing_error"] for i in rows],
            [i["clearance_obstacles"] for i in rows], [i["clearance_robots"] for i in rows],
            [i["collision"] for i in rows], [i["saturated"] for i in rows], [i["tau"] for i in rows],
            [i["pose"] for i in rows])


def run_episode(env: Any, policy: Any, seed: int | None, robots: list[str], root: str | None,
                followers: list[str], pose_stride: int = 10,
                on_chunk: Callable[[int], None] | None = None, chunk: int | None = None) -> EpisodeHistory:
    """One episode of ``policy`` (driving ``env.possible_agents``) on ``env``, fused; returns the
    :class:`~rise_formation_env.bench.metrics.EpisodeHistory` that ``evaluation``'s ``env.step`` loop records.

    Args:
        env: a single PettingZoo ``ParallelEnv`` of this package (numba core); it is reset with ``seed``.
        policy: a reference policy of :mod:`rise_formation_env.controllers` on numba (see :func:`supports`); reset with ``seed``.
        robots, root, followers: the recorded robots (columns; ``robots`` = ``env.possible_agents``),
            the recorded root (or ``None``) and the followers, as ``evaluation``'s recorder.
        pose_stride: poses kept every this many samples (and the last).
        on_chunk: called with the number of samples done after every chunk (progress).
        chunk: samples per compiled call (default ``max_cycles // 20``).
    """
    why = supports(env, policy)
    if why is not None:
        raise ValueError(f"rollout.run_episode: cannot fuse: {why}")
    cfg = env.config
    T = int(cfg.sim.max_cycles)
    obs_d, infos = env.reset(seed=seed)
    policy.reset(seed=seed)
    N = env.core.n_robots
    name_idx = {n: k for k, n in enumerate(env.core.names)}
    cols = np.array([name_idx[a] for a in robots], dtype=np.int64)
    n = len(robots)
    r_t, r_ref = np.zeros(T + 1), np.zeros((T + 1, 3))
    r_sep, r_brg, r_cobs, r_crob = (np.zeros((T + 1, n)) for _ in range(4))
    r_coll, r_sat = np.zeros((T + 1, n), dtype=bool), np.zeros((T + 1, n), dtype=bool)
    r_tau, r_pose = np.zeros((T + 1, n, 2)), np.zeros((T + 1, n, 3))
    row0 = _reset_row(infos, robots, root)
    for arr, val in zip((r_t, r_ref, r_sep, r_brg, r_cobs, r_crob, r_coll, r_sat, r_tau, r_pose), row0):
        arr[0] = val
    out = env.core.new_raw()
    for dst, src in zip(out, env.core.last_raw):  # the reset's outputs: the next sample starts from them
        dst[...] = src
    D = out.obs.shape[2]
    ga, gb = _Group(policy, D), _Group(env.builtin_policy(), D)
    act = np.zeros((1, N, 2))
    prev = (np.zeros((1, N, 3)), np.zeros((1, N, 2)), np.zeros(out.fr.shape))
    records = (r_t, r_ref, r_sep, r_brg, r_cobs, r_crob, r_coll, r_sat, r_tau, r_pose)
    step = max(1, chunk if chunk is not None else T // 20)
    done = 0
    while done < T:  # the env truncates at max_cycles: at most T samples
        done += _drive(min(step, T - done), done, cols, act, ga.tuple(), gb.tuple(), env.core.kernel_state(),
                       env.core.kernel_params(), tuple(out), prev, records)
        if on_chunk is not None:
            on_chunk(done)
        if out.be[0, 0] or out.be[1, 0] or out.be[2, 0]:
            break
    env.finish_raw(out, prev if out.be[0].any() else None)  # a diverging last sample keeps the state before it
    if out.be[0, 0]:  # the diverging sample as held by the core (last finite state)
        r_pose[done] = out.pose[0, cols]
        for arr, f in ((r_sep, _F_SEP), (r_brg, _F_BRG), (r_cobs, _F_COBS), (r_crob, _F_CROB)):
            arr[done] = out.fr[f, 0, cols]
        r_tau[done] = out.tau[0, cols]
        r_ref[done] = out.ref_error[0]
    m = done + 1
    keep = list(range(0, m, max(1, int(pose_stride))))
    if keep[-1] != m - 1:
        keep.append(m - 1)
    i0 = infos[robots[0]] if robots else {}
    if i0.get("diverged"):  # flagged by the reset sample already (the recorder keeps the first flag)
        diverged, d_at, cause = True, i0.get("divergence_time"), i0.get("divergence_cause", "")
    else:
        diverged = bool(out.be[0, 0])
        d_at = float(env.core.diverged_at[0])
        d_at = None if d_at != d_at else d_at
        cause = env.core.cause_name(out.cause[0]) if diverged else ""
    if diverged:
        ended = "diverged"
    else:
        collided = bool(out.br[0, 0, cols].any())
        ended = "collision" if out.be[1, 0] and collided else "horizon"
    return EpisodeHistory(
        robots=tuple(robots), followers=tuple(followers), dt_control=float(env.dt_control),
        horizon_s=float(T * env.dt_control), t=r_t[:m].copy(), separation_error=r_sep[:m].copy(),
        bearing_error=r_brg[:m].copy(), ref_error=r_ref[:m].copy() if root is not None else np.zeros((m, 3)),
        clearance_obstacles=r_cobs[:m].copy(), clearance_robots=r_crob[:m].copy(), collision=r_coll[:m].copy(),
        saturated=r_sat[:m].copy(), tau=r_tau[:m].copy(), pose=r_pose[keep].copy(), pose_t=r_t[keep].copy(),
        diverged=diverged, divergence_time=(None if d_at is None else float(d_at)) if diverged else None,
        divergence_cause=str(cause), ended=ended,
    )
