"""Evaluate a policy on whole episodes: the Table II benchmark.

>>> from rise_formation_env import evaluate
>>> res = evaluate("nn_rise", "paper_scenario1_ideal", seeds=[0, 1], variant="stabilised")
>>> res.per_follower["F1"]["separation_error_m"]          # doctest: +SKIP
>>> open("result.json", "w").write(res.to_json())         # doctest: +SKIP

:func:`evaluate` runs one episode per seed (environment and policy reset with
that seed), records the true geometry the env reports in ``infos``, and
reduces it with :mod:`rise_formation_env.bench.metrics`. Seeds run together in the
batched env (:mod:`rise_formation_env.envs.vector`) when the policy has
``act_batch`` and the vector env is available, otherwise one after another in
the PettingZoo ``ParallelEnv``; both give the same numbers (same seeds, same
per-environment random streams, bit-identical batched arithmetic).

JSON layout of :meth:`EvaluationResult.to_json` (``null`` stands for "not
defined": no completed seed, or nothing to collide with):

==========================  ===================================================
key                         content
==========================  ===================================================
``scenario``                scenario name (the config's ``name:`` field)
``scenario_config``         the whole scenario as run (overrides applied; the
                            config fields of :class:`~rise_formation_env.sim.config.ScenarioConfig`),
                            so that a result of a scenario file of one's own is
                            self-contained: :meth:`EvaluationResult.config`
``controller``              controller name
``variant``                 controller variant (``paper`` = the printed laws)
``seeds``                   list of seeds, one episode each
``overrides``               env overrides passed to :func:`evaluate`
``params``                  controller parameter overrides
``per_follower``            follower -> ``separation_error_m``,
                            ``separation_error_m_std``, ``bearing_error_rad``,
                            ``bearing_error_rad_std`` (mean / sample std over the
                            completed seeds; std 0 with one seed), ``n_seeds``
``leader``                  ``position_error_m``, ``heading_error_rad`` to the
                            virtual reference (steady state, means over seeds)
``collisions``              ``total`` (collision onsets, all robots and seeds),
                            ``per_seed``, ``per_robot``, ``steps_in_collision``
``min_clearance_m``         ``obstacles``, ``robots``: minima over robots, time
                            and seeds; ``per_robot`` -> the same per robot
``diverged``                ``count``, ``seeds`` (the diverged ones), ``per_seed``:
                            list of ``{seed, diverged, time_s, cause, ended}``
``completed_seeds``         seeds that ran the whole horizon (errors defined)
``saturation_time_s``       robot -> mean seconds at the torque bound
``control_effort``          ``rms_wheel_torque_Nm`` and ``integral_N2m2s``:
                            robot -> mean over seeds
``per_seed``                list of the per-episode metrics
``steady_state_fraction``   0.5 (the last half of the run)
``horizon_s``               nominal run length of an episode, s
``sim_time_s``              simulated seconds, summed over seeds
``wall_time_s``             wall-clock seconds of the evaluation
``batched``                 whether the seeds ran in the batched env
``provenance``              ``version`` and ``commit`` of the package that ran it
``solver``                  a controller with an online solver (``mpc``): its
                            ``solver_stats()`` over the run (solves, failures by
                            kind, wall time per QP and per solve sample); ``{}``
                            otherwise
``recording``               optional (``evaluate --record``): the sampled
                            episodes of the replay page, see
                            :mod:`rise_formation_env.report.replay`; ignored by
                            :meth:`EvaluationResult.from_dict`
==========================  ===================================================
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .._provenance import provenance as _provenance
from .formatting import column_text, seeds_text
from .metrics import (
    STEADY_STATE_FRACTION,
    EpisodeHistory,
    EpisodeMetrics,
    HistoryRecorder,
    episode_metrics,
    info_arrays,
)

__all__ = ["EvaluationResult", "evaluate", "parse_seeds", "ProgressFn", "record_episodes"]

#: ``progress(done_episode_steps, total_episode_steps, message)``.
ProgressFn = Callable[[int, int, str], None]

_NONFINITE_ACTION = "policy returned a non-finite action"


# ---------------------------------------------------------------------------
# JSON helpers
# ---------------------------------------------------------------------------


def _clean(x: Any) -> Any:
    """Plain JSON values: numpy scalars -> Python, non-finite floats -> ``None``."""
    if isinstance(x, Mapping):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


def _mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return None, None
    std = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
    return float(np.mean(v)), std


def parse_seeds(spec: str | int | Iterable[int]) -> list[int]:
    """Seeds from ``"0-9"`` (inclusive range), ``"0,3,7"``, ``"5"``, an int or an iterable.

    Raises:
        ValueError: malformed text, negative seeds or an empty list.
    """
    if isinstance(spec, (bool, np.bool_)):
        raise ValueError(f"seeds: integers >= 0, got {spec!r}")
    if isinstance(spec, (int, np.integer)):
        out = [int(spec)]
    elif isinstance(spec, str):
        out = []
        for part in spec.replace(" ", "").split(","):
            if not part:
                continue
            if "-" in part[1:]:
                a, b = part.split("-", 1)
                try:
                    lo, hi = int(a), int(b)
                except ValueError:
                    raise ValueError(f"seeds: 'A-B', 'A,B,C' or 'A' with integers, got {spec!r}") from None
                if hi < lo:
                    raise ValueError(f"seeds: range {part!r} is empty (end before start)")
                out.extend(range(lo, hi + 1))
            else:
                try:
                    out.append(int(part))
                except ValueError:
                    raise ValueError(f"seeds: 'A-B', 'A,B,C' or 'A' with integers, got {spec!r}") from None
    else:
        out = []
        for s in spec:
            if isinstance(s, (bool, np.bool_)) or not isinstance(s, (int, np.integer)):
                raise ValueError(f"seeds: integers >= 0, got {s!r}")
            out.append(int(s))
    if not out:
        raise ValueError(f"seeds: at least one seed, got {spec!r}")
    if any(s < 0 for s in out):
        raise ValueError(f"seeds: integers >= 0, got {out}")
    return out


# ---------------------------------------------------------------------------
# Result
# ---------------------------------------------------------------------------


@dataclass
class EvaluationResult:
    """Aggregated metrics of :func:`evaluate` (JSON layout in the module docstring).

    Every field holds JSON-native values (``None`` for undefined numbers), so
    ``EvaluationResult.from_json(r.to_json()) == r``. :attr:`histories` (the
    recorded :class:`~rise_formation_env.bench.metrics.EpisodeHistory` of each seed,
    for figures) is not serialised and not compared.
    """

    scenario: str
    controller: str
    variant: str | None
    seeds: list[int]
    per_follower: dict[str, dict[str, Any]]
    leader: dict[str, Any]
    collisions: dict[str, Any]
    min_clearance_m: dict[str, Any]
    diverged: dict[str, Any]
    completed_seeds: list[int]
    saturation_time_s: dict[str, Any]
    control_effort: dict[str, Any]
    per_seed: list[dict[str, Any]]
    sim_time_s: float
    wall_time_s: float
    horizon_s: float
    steady_state_fraction: float = STEADY_STATE_FRACTION
    batched: bool = False
    overrides: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    scenario_config: dict[str, Any] | None = field(default=None, repr=False)
    solver: dict[str, Any] = field(default_factory=dict)
    histories: list[EpisodeHistory] = field(default_factory=list, repr=False, compare=False)

    # -- serialisation ---------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON object (plain dict; no histories)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "histories"}
        return _clean(d)

    def to_json(self, path: str | os.PathLike | None = None, indent: int = 2) -> str:
        """The result as JSON text; also written to ``path`` if given (missing parent folders are created)."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False)
        if path is not None:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")
        return text

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "EvaluationResult":
        names = {f.name for f in dataclasses.fields(cls)} - {"histories"}
        data = {k: v for k, v in data.items() if k != "recording"}  # evaluate --record (replay page data)
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"EvaluationResult: unknown key(s) {unknown}; allowed: {sorted(names)}")
        return cls(**{k: v for k, v in data.items()})

    @classmethod
    def from_json(cls, text_or_path: str | os.PathLike) -> "EvaluationResult":
        """Load from JSON text or a path to a JSON file."""
        s = os.fspath(text_or_path)
        if not s.lstrip().startswith("{"):
            with open(s, encoding="utf-8") as fh:
                s = fh.read()
        return cls.from_dict(json.loads(s))

    # -- convenience -------------------------------------------------------
    def config(self) -> Any:
        """The :class:`~rise_formation_env.sim.config.ScenarioConfig` the run used.

        From :attr:`scenario_config` (a scenario file of one's own need not be
        found again); a result written before that field existed falls back to
        the shipped scenario named :attr:`scenario` with :attr:`overrides`.
        """
        from ..sim.config import load_scenario

        if self.scenario_config is not None:
            return load_scenario(self.scenario_config)
        return load_scenario(self.scenario, **dict(self.overrides))

    @property
    def followers(self) -> list[str]:
        return list(self.per_follower)

    def table(self, reference: Mapping[str, Mapping[str, float]] | None = None, title: str | None = None) -> str:
        """A Table-II-like text table (see :func:`format_table`)."""
        return format_table(self, reference=reference, title=title)


# ---------------------------------------------------------------------------
# Aggregation
# ---------------------------------------------------------------------------


def _aggregate(
    metrics: list[EpisodeMetrics],
    seeds: list[int],
    robots: Sequence[str],
    followers: Sequence[str],
) -> dict[str, Any]:
    done = [m.completed for m in metrics]
    per_follower = {}
    for f in followers:
        s_mean, s_std = _mean_std([m.separation_error_m[f] for m, ok in zip(metrics, done) if ok])
        b_mean, b_std = _mean_std([m.bearing_error_rad[f] for m, ok in zip(metrics, done) if ok])
        per_follower[f] = {
            "separation_error_m": s_mean,
            "separation_error_m_std": s_std,
            "bearing_error_rad": b_mean,
            "bearing_error_rad_std": b_std,
            "n_seeds": int(sum(done)),
        }
        for key in ("peak_separation", "final_separation", "previous_separation",
                    "peak_bearing", "final_bearing", "previous_bearing"):
            unit = "_m" if "separation" in key else "_rad"
            per_follower[f][key + "_error" + unit] = _mean_std(
                [m.convergence[key][f] for m, ok in zip(metrics, done) if ok])[0]
    lp, lp_std = _mean_std([m.leader_position_error_m for m, ok in zip(metrics, done) if ok])
    lh, lh_std = _mean_std([m.leader_heading_error_rad for m, ok in zip(metrics, done) if ok])
    leader = {"position_error_m": lp, "position_error_m_std": lp_std,
              "heading_error_rad": lh, "heading_error_rad_std": lh_std}
    coll_per_seed = [int(sum(m.collisions.values())) for m in metrics]
    collisions = {
        "total": int(sum(coll_per_seed)),
        "per_seed": coll_per_seed,
        "per_robot": {r: int(sum(m.collisions[r] for m in metrics)) for r in robots},
        "steps_in_collision": int(sum(sum(m.collision_steps.values()) for m in metrics)),
    }

    def _min(vals):
        v = [x for x in vals if x is not None and math.isfinite(x)]
        return float(min(v)) if v else None

    per_robot_cl = {
        r: {"obstacles": _min([m.min_clearance_obstacles_m[r] for m in metrics]),
            "robots": _min([m.min_clearance_robots_m[r] for m in metrics])}
        for r in robots
    }
    min_clear = {
        "obstacles": _min([v["obstacles"] for v in per_robot_cl.values()]),
        "robots": _min([v["robots"] for v in per_robot_cl.values()]),
        "per_robot": per_robot_cl,
    }
    div_rows = [
        {"seed": s, "diverged": m.diverged, "time_s": m.divergence_time_s, "cause": m.divergence_cause,
         "ended": m.ended}
        for s, m in zip(seeds, metrics)
    ]
    diverged = {"count": int(sum(m.diverged for m in metrics)),
                "seeds": [s for s, m in zip(seeds, metrics) if m.diverged],
                "per_seed": div_rows}
    sat = {r: float(np.mean([m.saturation_time_s[r] for m in metrics])) for r in robots}
    effort = {
        "rms_wheel_torque_Nm": {r: float(np.mean([m.effort_rms_Nm[r] for m in metrics])) for r in robots},
        "integral_N2m2s": {r: float(np.mean([m.effort_integral[r] for m in metrics])) for r in robots},
    }
    per_seed = []
    for s, m in zip(seeds, metrics):
        row = dataclasses.asdict(m)
        per_seed.append({"seed": s, **row})
    return dict(
        per_follower=per_follower,
        leader=leader,
        collisions=collisions,
        min_clearance_m=min_clear,
        diverged=diverged,
        completed_seeds=[s for s, ok in zip(seeds, done) if ok],
        saturation_time_s=sat,
        control_effort=effort,
        per_seed=per_seed,
        sim_time_s=float(sum(m.sim_time_s for m in metrics)),
    )


# ---------------------------------------------------------------------------
# Runners
# ---------------------------------------------------------------------------


def _policy_for(policy_or_name: Any, env: Any, variant: str | None, params: Mapping[str, Any]) -> Any:
    if isinstance(policy_or_name, str):
        from .. import controllers

        return controllers.make(policy_or_name, env, variant=variant, **params)
    if hasattr(policy_or_name, "act"):
        if params:
            raise ValueError("params: only with a controller name (the policy object is already built)")
        return policy_or_name
    if callable(policy_or_name):
        return policy_or_name(env)
    raise TypeError(
        f"policy_or_name: a controller name, a policy with act()/reset(), or a callable env -> policy; "
        f"got {type(policy_or_name).__name__}"
    )


def _names(policy_or_name: Any, policy: Any, variant: str | None) -> tuple[str, str | None]:
    if isinstance(policy_or_name, str):
        return policy_or_name, variant if variant is not None else getattr(policy, "variant", None)
    name = getattr(policy, "name", None) or type(policy).__name__
    return str(name), variant if variant is not None else getattr(policy, "variant", None)


def _recorder(env: Any, pose_stride: int, num_envs: int, columns: Sequence[int] | None) -> HistoryRecorder:
    """A recorder of the agents of ``env`` (a ParallelEnv or a batched env): the formation root
    (if an agent) and the followers among them."""
    agents = list(env.possible_agents)
    parent = env.graph.parent
    names = list(env.graph.names)
    root = names[0] if parent[0] < 0 and names[0] in agents else None
    followers = [a for a in agents if parent[names.index(a)] >= 0]
    cfg = env.config
    return HistoryRecorder(
        agents, root, followers, env.dt_control, cfg.sim.max_cycles * env.dt_control,
        capacity=cfg.sim.max_cycles + 1, pose_stride=pose_stride, num_envs=num_envs, columns=columns,
    )


def _bad_agents(act: np.ndarray, agents: Sequence[str]) -> list[list[str]]:
    """Per environment, the agents whose action ``(E, A, 2)`` is not finite."""
    finite = np.isfinite(act).all(axis=-1)
    return [[agents[i] for i in np.flatnonzero(~row)] for row in finite]


class _ParallelFace:
    """A ParallelEnv and a policy with ``act(obs_dict)`` as a batch of one environment
    (the seeds run one after another)."""

    def __init__(self, env: Any, policy: Any):
        self.env, self.policy = env, policy
        self.columns = None  # its infos cover exactly the agents
        self.num_envs = 1

    def reset(self, seeds: Sequence[int], rec: HistoryRecorder) -> None:
        self.obs, infos = self.env.reset(seed=seeds[0])
        self.policy.reset(seed=seeds[0])
        self._append(infos, rec)

    def _append(self, infos: Mapping[str, Any], rec: HistoryRecorder) -> None:
        self.ia = info_arrays(infos, rec.robots, rec.root)
        rec.append(self.ia)

    def act(self) -> tuple[Any, list[list[str]]]:
        env = self.env
        actions = self.policy.act(self.obs)
        bad = [a for a in env.agents if not np.all(np.isfinite(np.asarray(actions.get(a, 0.0), dtype=float)))]
        return actions, [bad]

    def step(self, actions: Any, rec: HistoryRecorder) -> tuple[np.ndarray, np.ndarray]:
        self.obs, _, terms, truncs, infos = self.env.step(actions)
        self._append(infos, rec)
        term = any(terms.values())
        return np.array([term]), np.array([term or any(truncs.values())])


class _BatchFace:
    """A batched env and a policy with ``act_batch``/``reset_batch``: all seeds at once; each
    environment is recorded until its first episode ends (the auto-reset is ignored after that)."""

    def __init__(self, venv: Any, policy: Any, num_envs: int):
        self.venv, self.policy, self.num_envs = venv, policy, num_envs
        names = list(venv.graph.names)
        self.columns = [names.index(a) for a in venv.possible_agents]  # batch_infos covers all robots

    def reset(self, seeds: Sequence[int], rec: HistoryRecorder) -> None:
        from ..envs.vector import batch_infos  # the vector env's (E, N) info arrays

        self._batch_infos = batch_infos
        self.obs, info = self.venv.reset(seed=list(seeds))
        self.policy.reset_batch(np.ones(len(seeds), dtype=bool), list(seeds), num_envs=len(seeds))
        self.ia = batch_infos(info)
        rec.append(self.ia)

    def act(self) -> tuple[np.ndarray, list[list[str]]]:
        act = self.policy.act_batch(self.obs)
        bad = _bad_agents(act, self.venv.possible_agents)
        if any(bad):
            act = np.where(np.isfinite(act), act, 0.0)  # the others continue; those envs are recorded no further
        return act, bad

    def step(self, act: np.ndarray, rec: HistoryRecorder) -> tuple[np.ndarray, np.ndarray]:
        E = self.num_envs
        self.obs, _, term, trunc, info = self.venv.step(act)
        self.ia = self._batch_infos(info)
        rec.append(self.ia)
        term = np.asarray(term).reshape(E, -1).any(axis=1)
        trunc = np.asarray(trunc).reshape(E, -1).any(axis=1)
        return term, term | trunc


def _record(face: Any, rec: HistoryRecorder, seeds: Sequence[int], progress: ProgressFn | None, label: str,
            probe: Callable | None, probe_stride: int, done_steps: int, total: int, max_cycles: int,
            probe_dense: int = 0) -> None:
    """Run ``face`` (seeds ``seeds`` side by side) until every environment's first episode ended."""
    tick = max(1, max_cycles // 20)
    E = rec.E
    face.reset(seeds, rec)
    n = 0
    while np.any(rec.live):
        act, bad = face.act()
        for e in np.flatnonzero([bool(b) for b in bad] & rec.live):
            rec.mark_diverged(float(face.ia["t"][e]), f"{_NONFINITE_ACTION} for {bad[e]}", ended="policy", e=e)
            rec.end("policy", e)
        if not rec.live.any():
            break
        term, done = face.step(act, rec)
        n += 1
        if probe is not None and (n <= probe_dense or n % probe_stride == 0):
            rec.append_extra(face.ia["t"], probe(face.policy))
        for e in np.flatnonzero(rec.live & done):
            rec.end("collision" if term[e] and np.any(face.ia["collision"][e]) else "horizon", e)
        if progress is not None and n % tick == 0:
            progress(done_steps + n * E, total, label)
    if progress is not None:
        progress(done_steps + max_cycles * E, total, label)


def record_episodes(env: Any, policy: Any, seeds: Sequence[int], *, batched: bool = False, pose_stride: int = 10,
                    progress: ProgressFn | None = None, label: str = "", probe: Callable | None = None,
                    probe_stride: int = 100, fuse: bool = True, probe_dense: int = 0) -> list[EpisodeHistory]:
    """The recorded history of one episode per seed: the one evaluation path.

    Args:
        env: a ParallelEnv (``batched=False``: the seeds run one after another,
            ``policy.reset(seed)`` / ``policy.act(obs_dict)``) or a batched env
            with ``num_envs == len(seeds)`` (``batched=True``: all at once,
            ``policy.reset_batch`` / ``policy.act_batch``).
        policy: the policy, built for ``env``.
        seeds: one episode each (environment and policy reset with that seed).
        pose_stride, progress, label, probe, probe_stride, probe_dense: as for :func:`evaluate`
            (``label`` is the progress message).
        fuse: with ``batched=False``, a reference policy on numba (and no probe) runs inside the
            compiled env step (:func:`rise_formation_env.bench.rollout.run_episode`: the same histories,
            many control samples per Python call); ``False`` forces the ``env.step`` loop.

    Returns:
        one :class:`~rise_formation_env.bench.metrics.EpisodeHistory` per seed, in order.
        A policy's non-finite action ends that episode as a divergence
        (``ended="policy"``).
    """
    max_cycles = env.config.sim.max_cycles
    total = len(seeds) * max_cycles
    if batched:
        face = _BatchFace(env, policy, len(seeds))
        rec = _recorder(env, pose_stride, len(seeds), face.columns)
        _record(face, rec, seeds, progress, label, probe, probe_stride, 0, total, max_cycles, probe_dense)
        return [rec.history(e) for e in range(len(seeds))]
    from . import rollout

    fused = fuse and probe is None and rollout.supports(env, policy) is None  # built-in policy: inside the kernel
    out = []
    for k, seed in enumerate(seeds):
        rec = _recorder(env, pose_stride, 1, None)
        if fused:  # same history as the env.step loop (tests/test_rollout.py)
            tell = None if progress is None else (lambda n, d=k * max_cycles: progress(d + n, total, label))
            out.append(rollout.run_episode(env, policy, seed, list(rec.robots), rec.root, list(rec.followers),
                                           pose_stride, on_chunk=tell))
            if progress is not None:
                progress((k + 1) * max_cycles, total, label)
            continue
        _record(_ParallelFace(env, policy), rec, [seed], progress, label, probe, probe_stride, k * max_cycles, total,
                max_cycles, probe_dense)
        out.append(rec.history())
    return out


def _vector_module():
    try:
        from ..envs import vector  # noqa: F401
    except ImportError:
        return None
    return vector if hasattr(vector, "make") else None


# ---------------------------------------------------------------------------
# evaluate
# ---------------------------------------------------------------------------


def evaluate(
    policy_or_name: Any,
    scenario: Any = "paper_scenario1",
    seeds: str | int | Iterable[int] = (0,),
    variant: str | None = None,
    *,
    params: Mapping[str, Any] | None = None,
    batched: bool | str = "auto",
    progress: ProgressFn | None = None,
    keep_histories: bool = True,
    pose_stride: int = 10,
    probe: Callable[[Any], Mapping[str, np.ndarray]] | None = None,
    probe_stride: int = 100,
    probe_dense: int = 0,
    **overrides: Any,
) -> EvaluationResult:
    """Run one whole episode per seed and return the Table II metrics.

    Args:
        policy_or_name: a controller name of :func:`rise_formation_env.controllers.available`
            (``nn_rise``, ``nn``, ``computed_torque``), a policy object with
            ``reset(seed)`` and ``act(obs_dict)`` (plus ``reset_batch``/``act_batch``
            for the batched path), or a callable ``env -> policy``.
        scenario: scenario name, YAML path, mapping or ``ScenarioConfig``.
        seeds: seeds (``"0-9"``, ``[0, 1, 2]``, ``5``); one episode each.
        variant: controller variant; ``None``: the scenario's ``controller.variant``
            when its ``controller.name`` is this controller (the paper scenarios ask
            for ``paper``, the printed laws, which diverge by design:
            :data:`~rise_formation_env.controllers.RECOMMENDED_VARIANTS` run), else
            ``paper`` (:func:`rise_formation_env.controllers.default_variant`); for a
            policy object, its ``variant`` attribute.
        params: controller parameter overrides (only with a name).
        batched: ``"auto"`` (the vector env when it exists and the policy has
            ``act_batch``), ``True`` (require it) or ``False`` (ParallelEnv loop).
        progress: ``progress(steps_done, steps_total, label)`` callback.
        keep_histories: keep each seed's :class:`EpisodeHistory` in
            :attr:`EvaluationResult.histories` (for figures).
        pose_stride: poses are kept every this many samples.
        probe: optional ``probe(policy) -> {name: (E, ...) array}`` called every
            ``probe_stride`` control samples (``E = 1`` in the sequential
            path); the values land in ``histories[i].extra`` (diagnostics such
            as NN weight norms; not part of the JSON).
        probe_dense: also call ``probe`` at every one of the first ``probe_dense``
            control samples (a run that diverges early still has a full series).
        **overrides: env overrides (``max_cycles=2000``, ``noise=False``,
            dotted config fields).

    Returns:
        :class:`EvaluationResult`. A diverging run is reported in
        ``diverged`` (time and cause) and excluded from the error means; it
        never raises.
    """
    from ..sim.config import to_dict
    from ..envs.parallel_env import parallel_env

    seeds = parse_seeds(seeds)
    params = dict(params or {})
    t0 = time.perf_counter()
    vec = _vector_module() if batched in ("auto", True) else None
    if batched is True and vec is None:
        raise RuntimeError("batched=True: rise_formation_env.envs.vector is not available")
    env = parallel_env(scenario, **overrides)
    policy = None
    use_batch = False
    if vec is not None and (len(seeds) > 1 or batched is True):
        venv = vec.make(env.config, num_envs=len(seeds))
        policy = _policy_for(policy_or_name, venv, variant, params)
        use_batch = hasattr(policy, "act_batch") and hasattr(policy, "reset_batch")
        if not use_batch and batched is True:
            raise RuntimeError("batched=True: the policy has no act_batch/reset_batch")
    if use_batch:
        label = f"{_names(policy_or_name, policy, variant)[0]} on {env.config.name}"
        histories = record_episodes(venv, policy, seeds, batched=True, pose_stride=pose_stride, progress=progress,
                                    label=label, probe=probe, probe_stride=probe_stride, probe_dense=probe_dense)
    else:
        policy = _policy_for(policy_or_name, env, variant, params)
        label = f"{_names(policy_or_name, policy, variant)[0]} on {env.config.name}"
        histories = record_episodes(env, policy, seeds, pose_stride=pose_stride, progress=progress, label=label,
                                    probe=probe, probe_stride=probe_stride, probe_dense=probe_dense)
    wall = time.perf_counter() - t0
    name, var = _names(policy_or_name, policy, variant)
    metrics = [episode_metrics(h) for h in histories]
    agg = _aggregate(metrics, seeds, histories[0].robots, histories[0].followers)
    res = EvaluationResult(
        scenario=env.config.name,
        controller=name,
        variant=var,
        seeds=list(seeds),
        wall_time_s=float(wall),
        horizon_s=float(env.config.sim.max_cycles * env.dt_control),
        batched=bool(use_batch),
        overrides=_clean({k: v for k, v in overrides.items()}),
        params=_clean(params),
        provenance=_provenance(),
        scenario_config=_clean(to_dict(env.config)),
        histories=histories if keep_histories else [],
        solver=_clean(policy.solver_stats()) if hasattr(policy, "solver_stats") else {},
        **agg,
    )
    for k in ("per_follower", "leader", "collisions", "min_clearance_m", "diverged", "saturation_time_s",
              "control_effort", "per_seed"):
        setattr(res, k, _clean(getattr(res, k)))
    env.close()
    return res


# ---------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------


def format_table(
    res: EvaluationResult,
    reference: Mapping[str, Mapping[str, float]] | None = None,
    title: str | None = None,
) -> str:
    """A text table like Table II: rows separation / bearing error, one column per follower.

    Args:
        res: the result.
        reference: optional ``{"separation_error_m": {F1: ...}, "bearing_error_rad": {...}}``
            printed as extra rows labelled ``paper`` (e.g. Table II's values).
        title: first line (default: controller, variant, scenario, seeds).
    """
    fol = res.followers
    lines = []
    seeds = res.seeds
    seed_txt = seeds_text(seeds)
    lines.append(title or f"{res.controller} [{res.variant}] on {res.scenario}, seeds {seed_txt} "
                          f"({len(res.completed_seeds)}/{len(seeds)} completed)")
    head = "  " + "average steady-state error".ljust(32) + "".join(f.rjust(9) for f in fol)
    lines.append(head)
    lines.append("  " + "-" * (len(head) - 2))
    for key, label in (("separation_error_m", "separation (m)"), ("bearing_error_rad", "bearing (rad)")):
        lines.append("  " + f"{label:15}measured".ljust(32)
                     + "".join(" " + column_text(res.per_follower[f][key]) for f in fol))
        lines.append("  " + f"{'':15}± std".ljust(32)
                     + "".join(" " + column_text(res.per_follower[f][key + "_std"]) for f in fol))
        if reference is not None and key in reference:
            lines.append("  " + f"{'':15}paper, Table II".ljust(32)
                         + "".join(" " + column_text(reference[key].get(f)) for f in fol))
    d = res.diverged
    if d["count"]:
        rows = [r for r in d["per_seed"] if r["diverged"]]
        first = min((r["time_s"] for r in rows if r["time_s"] is not None), default=None)
        causes = sorted({r["cause"] for r in rows})
        lines.append(f"  diverged: {d['count']}/{len(seeds)} seeds"
                     + (f", first at t = {first:.3f} s" if first is not None else "")
                     + f" ({'; '.join(causes)})")
    else:
        lines.append(f"  diverged: 0/{len(seeds)} seeds")
    mc = res.min_clearance_m
    lines.append(f"  collisions: {res.collisions['total']}   min clearance: obstacles "
                 f"{column_text(mc['obstacles'], 0, 3).strip()} m, robots {column_text(mc['robots'], 0, 3).strip()} m")
    sat = res.saturation_time_s
    eff = res.control_effort["rms_wheel_torque_Nm"]
    lines.append("  saturation (s): " + ", ".join(f"{k} {v:.2f}" for k, v in sat.items()))
    lines.append("  RMS wheel torque (N m): " + ", ".join(f"{k} {v:.2f}" for k, v in eff.items()))
    sv = getattr(res, "solver", None) or {}
    if sv.get("solves"):
        lines.append(f"  solver ({sv.get('solver')}): {sv['solves']} QPs, {sv.get('failures', 0)} failures"
                     f" (fell back), QP {1e3 * (sv.get('qp_time_mean_s') or 0):.1f} ms mean /"
                     f" {1e3 * (sv.get('qp_time_max_s') or 0):.1f} ms max, per solve sample"
                     f" {1e3 * (sv.get('sample_time_mean_s') or 0):.1f} ms mean /"
                     f" {1e3 * (sv.get('sample_time_p95_s') or 0):.1f} ms p95 /"
                     f" {1e3 * (sv.get('sample_time_max_s') or 0):.1f} ms max")
    lines.append(f"  simulated {res.sim_time_s:.1f} s in {res.wall_time_s:.1f} s wall"
                 f" ({'batched' if res.batched else 'sequential'})")
    return "\n".join(lines)
