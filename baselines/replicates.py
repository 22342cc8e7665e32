"""Replicate training runs: several training seeds of one model, shown as one leaderboard row.

A model is trained more than once with the same command but its ``--seed``; the shipped run is
``baselines/models/<name>`` (training seed 0) and each replicate a model folder of its own,
``baselines/models/<name>-seed<k>``, whose ``meta.json`` has ``train_seed: k`` and
``replicate_of: "<name>"`` (``baselines/training_script.replicate_fields`` writes both). The
leaderboard evaluates every run on the same evaluation seeds and shows one row per model
(:func:`aggregate`): the mean over training seeds, a 95 % bootstrap interval of it, the number of
training seeds and the shipped run named. The shipped run is whichever run was trained as ``<name>``
(seed 0), never the best replicate picked afterwards.

Statistics (:func:`stratified_bootstrap`), following the convention of ``rliable`` (Agarwal et al.,
*Deep RL at the Edge of the Statistical Precipice*, NeurIPS 2021): the scores are a matrix
``(training runs, evaluation seeds)``; a bootstrap sample resamples the training runs with
replacement independently in each evaluation-seed column (rliable's stratified bootstrap, the
evaluation seeds as its tasks) and the interval is the percentile interval of the statistic over the
samples. The statistic of a row is the mean over training runs of each run's mean over its completed
evaluation seeds (a run's mean is the number its own row would show); :func:`iqm` is rliable's
interquartile mean over all ``(training run, evaluation seed)`` episodes, an episode that ended early
(collision, divergence) counting as an infinite error. This module implements both with numpy:
``rliable`` 1.2.0 needs ``arch < 8``, whose last release (7.2.0) does not import with pandas 3
(``deprecate_kwarg() missing 1 required positional argument``), and installing it would mean
downgrading pandas.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = ["Run", "ModelGroup", "train_seed_of", "group_folders", "episode_scores", "stratified_bootstrap",
           "run_mean_statistic", "iqm", "aggregate", "BOOTSTRAP_REPS", "CONFIDENCE"]

#: bootstrap samples of an interval (fixed generator seed: the same interval on every regeneration).
BOOTSTRAP_REPS = 10_000
#: the interval's coverage.
CONFIDENCE = 0.95
#: ``meta.json`` fields a replicate must share with its shipped run (else it is not the same model).
SAME_FIELDS = ("kind", "algorithm", "scenario", "observation", "action_mode", "action_dim", "agents")


@dataclass(frozen=True)
class Run:
    """One training run: its folder, ``meta.json`` (a ``ModelMeta``) and training seed (``None``: not recorded)."""

    folder: str
    meta: Any
    train_seed: int | None


@dataclass(frozen=True)
class ModelGroup:
    """A model and its replicates: ``name`` (the shipped run's), ``runs`` (the shipped run first, then by
    training seed)."""

    name: str
    runs: tuple[Run, ...]

    @property
    def shipped(self) -> Run:
        return self.runs[0]


def train_seed_of(meta: Any) -> int | None:
    """The training seed of a run: ``meta.train_seed``, else the ``seed`` of the training config in
    ``meta.extra["config"]`` (folders written before ``train_seed`` existed), else ``None``."""
    if getattr(meta, "train_seed", None) is not None:
        return int(meta.train_seed)
    cfg = (meta.extra or {}).get("config")
    seed = cfg.get("seed") if isinstance(cfg, Mapping) else None
    return int(seed) if isinstance(seed, int) and not isinstance(seed, bool) else None


def group_folders(folders: Sequence[str], read_meta: Callable[[str], Any] | None = None) -> list[ModelGroup]:
    """Group model folders into models: each folder whose ``meta.replicate_of`` is ``None`` is a model;
    a folder with ``replicate_of: X`` joins the model named ``X``. Groups in the order of their shipped
    folders; runs by training seed after the shipped one.

    Raises:
        SystemExit: a replicate of a model that is not among ``folders``, a replicate that differs from
            its shipped run in one of :data:`SAME_FIELDS` (named), or two runs of a model with one
            training seed.
    """
    if read_meta is None:
        from rise_formation_env.learning.model_folders import read_meta
    runs = [Run(f, m, train_seed_of(m)) for f, m in ((f, read_meta(f)) for f in folders)]
    shipped = {r.meta.name: r for r in runs if getattr(r.meta, "replicate_of", None) is None}
    members: dict[str, list[Run]] = {name: [] for name in shipped}
    for r in runs:
        of = getattr(r.meta, "replicate_of", None)
        if of is None:
            continue
        if of not in shipped:
            raise SystemExit(f"replicates: {os.path.join(r.folder, 'meta.json')}: replicate_of {of!r} names no "
                             f"model folder here (models: {sorted(shipped)})")
        base = shipped[of].meta
        for name in SAME_FIELDS:
            if getattr(r.meta, name) != getattr(base, name):
                raise SystemExit(f"replicates: {os.path.join(r.folder, 'meta.json')}: {name} "
                                 f"{getattr(r.meta, name)!r} differs from its shipped run {of!r} "
                                 f"({getattr(base, name)!r}); a replicate is the same model, another seed")
        members[of].append(r)
    groups = []
    for name, first in shipped.items():
        rest = sorted(members[name], key=lambda r: (r.train_seed is None, r.train_seed or 0, r.meta.name))
        seen: dict[int, str] = {}
        for r in (first, *rest):
            if r.train_seed is not None and r.train_seed in seen:
                raise SystemExit(f"replicates: model {name!r}: {seen[r.train_seed]!r} and {r.meta.name!r} both "
                                 f"have training seed {r.train_seed}")
            if r.train_seed is not None:
                seen[r.train_seed] = r.meta.name
        groups.append(ModelGroup(name, (first, *rest)))
    return groups


# ---------------------------------------------------------------------------
# statistics
# ---------------------------------------------------------------------------

def episode_scores(result: Mapping[str, Any], key: str = "separation_error_m") -> np.ndarray:
    """Per evaluation seed of one run's result (the JSON of ``EvaluationResult``): the mean over the
    followers of the steady-state error ``key``; ``nan`` for an episode that did not complete (or has
    no error for a follower). Shape ``(n_seeds,)``."""
    done = set(result["completed_seeds"])
    out = []
    for s, p in zip(result["seeds"], result["per_seed"]):
        v = p.get(key) or {}
        vals = list(v.values())
        ok = s in done and vals and all(x is not None for x in vals)
        out.append(float(sum(vals) / len(vals)) if ok else math.nan)
    return np.asarray(out, dtype=float)


def run_mean_statistic(samples: np.ndarray) -> np.ndarray:
    """Mean over training runs (axis -2) of each run's mean over its completed evaluation seeds (axis -1,
    ``nan`` = not completed); ``nan`` when a run completed no seed. ``(..., runs, seeds) -> (...)``."""
    samples = np.asarray(samples, dtype=float)
    done = np.isfinite(samples)
    n = done.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_run = np.where(n > 0, np.where(done, samples, 0.0).sum(axis=-1) / np.maximum(n, 1), np.nan)
    return per_run.mean(axis=-1)


def iqm(samples: np.ndarray) -> np.ndarray:
    """rliable's interquartile mean over all ``(run, seed)`` episodes of the last two axes: the mean of the
    middle half after sorting (``scipy.stats.trim_mean(x, 0.25)``), ``nan`` (an early-ended episode)
    counted as ``+inf``. ``(..., runs, seeds) -> (...)``."""
    x = np.asarray(samples, dtype=float)
    flat = np.sort(np.where(np.isnan(x), np.inf, x).reshape(x.shape[:-2] + (-1,)), axis=-1)
    n = flat.shape[-1]
    cut = int(0.25 * n)  # scipy.stats.trim_mean's count trimmed at each end
    mid = flat[..., cut:n - cut]
    with np.errstate(invalid="ignore"):
        return mid.mean(axis=-1)


def stratified_bootstrap(scores: np.ndarray, statistic: Callable[[np.ndarray], np.ndarray] = run_mean_statistic,
                         reps: int = BOOTSTRAP_REPS, confidence: float = CONFIDENCE, seed: int = 0
                         ) -> tuple[float, float, float]:
    """``(point, low, high)``: the statistic of ``scores`` and its percentile bootstrap interval.

    Args:
        scores: ``(runs, seeds)``, ``nan`` for an episode without a score.
        statistic: vectorised ``(..., runs, seeds) -> (...)`` (:func:`run_mean_statistic`, :func:`iqm`).
        reps: bootstrap samples; each resamples the runs with replacement in every seed column
            independently (stratified by evaluation seed, as rliable's ``StratifiedBootstrap``).
        confidence: interval coverage (0.95: the 2.5th and 97.5th percentiles).
        seed: of the generator (the same interval every time).

    With one run every sample equals the data, so the interval is the point (no spread between
    training seeds is measurable). Non-finite points or samples give ``nan`` bounds.
    """
    x = np.asarray(scores, dtype=float)
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"scores: a (runs, seeds) matrix, got shape {x.shape}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: in (0, 1), got {confidence}")
    point = float(statistic(x))
    runs, seeds = x.shape
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, runs, size=(reps, runs, seeds))
    samples = x[idx, np.arange(seeds)]  # (reps, runs, seeds): column j drawn from column j's runs
    stats = statistic(samples)
    if not np.all(np.isfinite(stats)):
        return point, math.nan, math.nan
    tail = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(stats, [tail, 100.0 - tail])
    return point, float(lo), float(hi)


# ---------------------------------------------------------------------------
# one row from several runs
# ---------------------------------------------------------------------------

def _mean_or_none(values: Sequence[float | None]) -> float | None:
    return None if not values or any(v is None for v in values) else float(sum(values) / len(values))


def _std_or_none(values: Sequence[float | None]) -> float | None:
    if len(values) < 2 or any(v is None for v in values):
        return None
    m = sum(values) / len(values)
    return float(math.sqrt(sum((v - m) ** 2 for v in values) / len(values)))


def _min_or_none(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return min(vals) if vals else None


def _follower_dicts(dicts: Sequence[Mapping[str, float | None] | None]) -> dict[str, float | None] | None:
    if not dicts or any(not d for d in dicts):
        return None
    return {f: _mean_or_none([d.get(f) for d in dicts]) for f in dicts[0]}


def aggregate(results: Sequence[Mapping[str, Any]], train_seeds: Sequence[int | None],
              names: Sequence[str] | None = None) -> dict[str, Any]:
    """One result from the results of several training runs on the same evaluation seeds (the JSON of
    ``EvaluationResult`` each; ``train_seeds`` and ``names`` per run, the shipped run first).

    The schema is the input's, so that the leaderboard's tables and targets read it as any row:
    ``seeds`` and ``completed_seeds`` are the ``(training seed, evaluation seed)`` episodes
    (``"t<k>/<seed>"``), ``diverged``/``collisions`` counted over all of them, ``per_follower`` errors
    the mean over training runs of each run's (``None`` when a run has none) with ``*_std`` the standard
    deviation over training runs, saturation and effort the mean over runs, the least clearance the
    least over runs. Plus ``replicates``: ``{n, train_seeds, names, shipped, runs: [{name, train_seed,
    completed, seeds, separation_m, bearing_rad}], separation: {mean, low, high, iqm, iqm_low,
    iqm_high}, bearing: {...}, confidence, reps}`` (:func:`stratified_bootstrap`).

    Raises:
        ValueError: no results, lengths differ, or the runs were not evaluated on the same seeds.
    """
    if not results:
        raise ValueError("results: at least one run")
    names = list(names) if names is not None else [f"run {i}" for i in range(len(results))]
    if len(train_seeds) != len(results) or len(names) != len(results):
        raise ValueError("train_seeds, names: one per result")
    seeds = list(results[0]["seeds"])
    for r, n in zip(results, names):
        if list(r["seeds"]) != seeds:
            raise ValueError(f"{n}: evaluated on seeds {r['seeds']}, not {seeds} as {names[0]}")
    tags = [f"t{'?' if k is None else k}" for k in train_seeds]
    out: dict[str, Any] = {k: v for k, v in results[0].items()}
    out["seeds"] = [f"{t}/{s}" for t in tags for s in seeds]
    out["completed_seeds"] = [f"{t}/{s}" for t, r in zip(tags, results) for s in r["completed_seeds"]]
    out["per_seed"] = [dict(p, seed=f"{t}/{p.get('seed')}") for t, r in zip(tags, results) for p in r["per_seed"]]
    div = [dict(p, seed=f"{t}/{p.get('seed')}") for t, r in zip(tags, results) for p in r["diverged"]["per_seed"]]
    out["diverged"] = {"count": sum(int(r["diverged"]["count"]) for r in results),
                       "seeds": [f"{t}/{s}" for t, r in zip(tags, results) for s in r["diverged"]["seeds"]],
                       "per_seed": div}
    out["collisions"] = dict(results[0]["collisions"], total=sum(int(r["collisions"]["total"]) for r in results),
                             per_seed=[c for r in results for c in r["collisions"].get("per_seed", [])])
    mc = [r.get("min_clearance_m") or {} for r in results]
    out["min_clearance_m"] = {"obstacles": _min_or_none([m.get("obstacles") for m in mc]),
                              "robots": _min_or_none([m.get("robots") for m in mc])}
    pf = {}
    for f in results[0]["per_follower"]:
        row = dict(results[0]["per_follower"][f])
        for key in ("separation_error_m", "bearing_error_rad"):
            vals = [r["per_follower"][f][key] for r in results]
            row[key] = _mean_or_none(vals)
            row[key + "_std"] = _std_or_none(vals)
        row["n_seeds"] = sum(int(r["per_follower"][f].get("n_seeds") or 0) for r in results)
        pf[f] = row
    out["per_follower"] = pf
    out["saturation_time_s"] = _follower_dicts([r.get("saturation_time_s") for r in results])
    eff = [(r.get("control_effort") or {}).get("rms_wheel_torque_Nm") for r in results]
    out["control_effort"] = {"rms_wheel_torque_Nm": _follower_dicts(eff)}
    out["wall_time_s"] = sum(float(r.get("wall_time_s") or 0.0) for r in results)

    def follower_mean(r: Mapping[str, Any], key: str) -> float | None:
        return _mean_or_none([v[key] for v in r["per_follower"].values()])

    rep: dict[str, Any] = {
        "n": len(results), "train_seeds": list(train_seeds), "names": names, "shipped": names[0],
        "confidence": CONFIDENCE, "reps": BOOTSTRAP_REPS,
        "runs": [{"name": n, "train_seed": k, "completed": len(r["completed_seeds"]), "seeds": len(r["seeds"]),
                  "separation_m": follower_mean(r, "separation_error_m"),
                  "bearing_rad": follower_mean(r, "bearing_error_rad")}
                 for n, k, r in zip(names, train_seeds, results)]}
    for what, key in (("separation", "separation_error_m"), ("bearing", "bearing_error_rad")):
        scores = np.stack([episode_scores(r, key) for r in results])
        mean, lo, hi = stratified_bootstrap(scores, run_mean_statistic)
        q, qlo, qhi = stratified_bootstrap(scores, iqm)
        rep[what] = {k: (None if not math.isfinite(v) else v) for k, v in
                     (("mean", mean), ("low", lo), ("high", hi), ("iqm", q), ("iqm_low", qlo), ("iqm_high", qhi))}
    out["replicates"] = rep
    return out

