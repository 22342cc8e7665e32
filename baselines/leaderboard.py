"""The leaderboard: the paper's analytic controllers, tuned and at their printed gains, and every shipped
learned policy, track by track, on the same metrics.

One maintainer command regenerates ``docs/leaderboard.md``, the learning-curve figure and (with
``--readme``) the README's generated ``leaderboard`` block::

    python baselines/leaderboard.py --out docs/leaderboard.md --readme README.md

Tracks (:data:`TRACKS`, a table of :class:`Track` and :class:`RowSpec`): the kinematic track, in which
the followers command ``(v_c, ω_c)`` and an inner loop tracks it (the env's PI loop, or a torque law of
the paper), and the torque track, in which they command wheel torques. Each track has its scenario, its
rows (analytic controllers at the paper's gains, the same controllers at gains tuned by
``rise-formation tune`` on training seeds, shipped in ``configs/tuned/``, baselines) and every model
folder under ``baselines/models/`` whose action mode is the track's. All run on ``--seeds`` (default
``100-104``), which neither training nor tuning used (checked against each model's ``meta.json`` and
each tuned file's seeds). The targets of each track (:func:`targets`) are stated against its tuned row.

A tuned row reads its gains from its file and never retunes; the file names the command that wrote it
(:attr:`RowSpec.tune_command`), its seeds, budget and wall time. A row whose file is missing, a track
whose scenario or inner loop does not exist in this checkout, and a model row whose extra is not
installed are marked "not evaluated (...)" with the reason, and every other row is evaluated. The model
rows need the extra their folders need (``rise_formation_env.learning.model_folders.model_requirements``:
``rl``, torch and safetensors, for the weights-only folders shipped here); the command prints them first.

A model trained from several training seeds (the shipped folder ``<name>`` and its replicates
``<name>-seed<k>``, ``meta.json`` ``replicate_of``; :mod:`baselines.replicates`) is one row: every run is
evaluated, the row shows the mean over training seeds with a 95 % stratified-bootstrap interval, the
number of training seeds and the shipped run (:func:`group_model_rows`), and the targets are judged on
that mean; a table per track lists the runs one by one (:func:`replicate_table`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import shlex
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
MODELS = os.path.join(HERE, "models")

from rise_formation_env.bench.formatting import fixed_text, mean_std_text  # noqa: E402  (the package beside this folder)

#: training (or tuning) budget of a headline row, s (a target: it trains or tunes within it).
WALL_LIMIT_S = 30 * 60


@dataclass(frozen=True)
class RowSpec:
    """One row of a track that is not a model folder.

    Attributes:
        label: the row's name in the tables.
        kind: ``"analytic"`` (paper or variant gains), ``"tuned"`` (gains from ``tuned``) or ``"baseline"``.
        controller, variant: the analytic controller (``kind`` analytic or tuned).
        tuned: path of the tuned-gains file (``best.json`` of ``rise-formation tune``), repository-relative.
        tune_command: the command that writes ``tuned`` (named in the table when the file is missing).
        factory: key of :data:`FACTORIES` (``kind`` baseline): ``env -> policy``.
        params: controller parameters of an analytic row (e.g. the MPC's solve period).
        extra: the optional extra the row needs (a key of :data:`ROW_EXTRAS`); without it the row is
            "not evaluated" with the install command.
    """

    label: str
    kind: str
    controller: str | None = None
    variant: str | None = None
    tuned: str | None = None
    tune_command: str | None = None
    factory: str | None = None
    params: Mapping[str, Any] = field(default_factory=dict)
    extra: str | None = None


@dataclass(frozen=True)
class TargetSpec:
    """A target of a track: ``check`` is a key of :data:`TARGET_CHECKS`, ``ratio`` its bound."""

    check: str
    ratio: float | None = None


@dataclass(frozen=True)
class Track:
    """One leaderboard section.

    Attributes:
        key, title: identifier and section title.
        scenario: the scenario every row runs on; ``overrides`` env overrides of every row (dotted
            config fields, e.g. the inner loop).
        action_mode: the ``meta.json`` action mode of the model folders on this track.
        rows: the non-model rows, in table order.
        reference: label of the paper-gain row the tuned row is compared with.
        tuned_reference: label of the tuned row the targets are stated against.
        targets: the track's targets.
        note: what the track is (one paragraph).
        robustness: also run the reference, the tuned row and the models on ``--robustness-seeds``.
    """

    key: str
    title: str
    scenario: str
    action_mode: str
    rows: tuple[RowSpec, ...]
    reference: str
    tuned_reference: str | None
    targets: tuple[TargetSpec, ...]
    note: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    robustness: bool = False


def _tune_cmd(controller: str, variant: str, scenario: str, space: str, trials: int, seeds: str, out: str,
              extra: str = "") -> str:
    return (f"nice -n 5 rise-formation tune --controller {controller} --variant {variant} --scenario {scenario} "
            f"{extra}--params {space} --trials {trials} --seeds {seeds} --batch 2 --workers 2 --out {out}")


LAW10_SPACE = "k1=0.5:50:log,k2=0.5:50:log,k3=0.5:50:log"
RISE_SPACE = ("k_s=10:1000:log,beta2=1:100:log,K_beta=1:100:log,alpha0=0.5:30:log,"
              "k1=0.5:50:log,k2=0.5:50:log,k3=0.5:50:log")
NN_SPACE = "k_s=10:1000:log,k1=0.5:50:log,k2=0.5:50:log,k3=0.5:50:log"
CT_SPACE = "K_ct=2:200:log,k1=0.5:50:log,k2=0.5:50:log,k3=0.5:50:log"

#: the NN/RISE inner loop of the kinematic track: the torque law of ``stabilised_high_gain`` (the printed
#: law, ``inner_variant: paper``, diverges in this plant as it does at the torque level).
INNER_NN_RISE = {"action.inner_loop": "nn_rise", "action.inner_variant": "stabilised_high_gain"}

_KINEMATIC_BASELINES = (
    RowSpec("residual, zero correction", "baseline", factory="zero_residual"),
    RowSpec("hold leader velocity (no feedback)", "baseline", factory="hold"),
)
#: the model-predictive reference on the kinematic PI track (the ``mpc`` extra): one QP per follower every
#: 40 ms (two control samples of ``rl_followers``), 25 steps = 1 s ahead, its command tracked by the PI loop
MPC_ROW = RowSpec("MPC (receding-horizon QP)", "analytic", "mpc", "paper", params={"dt": 0.04, "horizon": 25},
                  extra="mpc")
_KINEMATIC_TARGETS = (TargetSpec("scratch_per_follower", 3.0), TargetSpec("residual_mean", 0.9),
                      TargetSpec("bc_complete"), TargetSpec("best_both", 0.8))

#: The tracks of the leaderboard, in document order.
TRACKS: tuple[Track, ...] = (
    Track(
        key="kinematic_pi", title="Kinematic track, PI inner loop", scenario="rl_followers",
        action_mode="velocity",
        rows=(RowSpec("law (10), paper gains", "analytic", "nn_rise", "stabilised_high_gain"),
              RowSpec("law (10), tuned", "tuned", "nn_rise", "stabilised_high_gain",
                      tuned="configs/tuned/kinematic_pi_law10.json",
                      tune_command=_tune_cmd("nn_rise", "stabilised_high_gain", "rl_followers", LAW10_SPACE, 100,
                                             "0-5", "tune_out/kinematic_pi")),
              MPC_ROW, *_KINEMATIC_BASELINES),
        reference="law (10), paper gains", tuned_reference="law (10), tuned",
        targets=_KINEMATIC_TARGETS + (TargetSpec("marl_mean", 1.5),),
        note=("Scenario `rl_followers`: the followers command `(v_c, ω_c)` every 20 ms and the env's PI loop "
              "tracks it at the 1 ms physics step. Every analytic controller returns the kinematic command of "
              "eq. (10) here (the torque laws are not used), so the analytic rows are law (10) at the paper's "
              "gains (k1 = k2 = 5, k3 = 16.5) and at the tuned gains. The MPC row (the `mpc` extra, not a "
              "controller of the paper) replaces law (10) by a receding-horizon QP per follower, solved every "
              "40 ms over 1 s ahead (`--param dt=0.04 --param horizon=25`), tracked by the same PI loop."),
        robustness=True),
    Track(
        key="kinematic_nn_rise", title="Kinematic track, NN/RISE inner loop", scenario="rl_followers",
        overrides=INNER_NN_RISE, action_mode="velocity",
        rows=(RowSpec("law (10), paper gains", "analytic", "nn_rise", "stabilised_high_gain"),
              RowSpec("law (10), tuned", "tuned", "nn_rise", "stabilised_high_gain",
                      tuned="configs/tuned/kinematic_nn_rise_law10.json",
                      tune_command=_tune_cmd("nn_rise", "stabilised_high_gain", "rl_followers", LAW10_SPACE, 100,
                                             "0-5", "tune_out/kinematic_nn_rise",
                                             "--set action.inner_loop=nn_rise "
                                             "--set action.inner_variant=stabilised_high_gain ")),
              *_KINEMATIC_BASELINES),
        reference="law (10), paper gains", tuned_reference="law (10), tuned", targets=_KINEMATIC_TARGETS,
        note=("Scenario `rl_followers` with `action.inner_loop: nn_rise` (`inner_variant: stabilised_high_gain`, "
              "the configuration of the shipped scenario `rl_followers_nn_rise`): "
              "the commanded `(v_c, ω_c)` is "
              "tracked at every physics step by the NN/RISE torque law (19)-(21), (30), (31), as the paper "
              "composes its kinematic controller (10) with its torque controller. The analytic outer loop is "
              "law (10) at the paper's and at tuned gains; the learned velocity policies drive the same "
              "torque loop.")),
    Track(
        key="torque", title="Torque track", scenario="rl_torque", action_mode="torque",
        rows=(RowSpec("nn_rise/stabilised_high_gain", "analytic", "nn_rise", "stabilised_high_gain"),
              RowSpec("nn_rise/stabilised_high_gain, tuned", "tuned", "nn_rise", "stabilised_high_gain",
                      tuned="configs/tuned/torque_nn_rise.json",
                      tune_command=_tune_cmd("nn_rise", "stabilised_high_gain", "rl_torque", RISE_SPACE, 80, "0-3",
                                             "tune_out/torque_nn_rise")),
              RowSpec("nn_rise/stabilised", "analytic", "nn_rise", "stabilised"),
              RowSpec("nn_rise/paper", "analytic", "nn_rise", "paper"),
              RowSpec("nn/stabilised_high_gain", "analytic", "nn", "stabilised_high_gain"),
              RowSpec("nn/stabilised_high_gain, tuned", "tuned", "nn", "stabilised_high_gain",
                      tuned="configs/tuned/torque_nn.json",
                      tune_command=_tune_cmd("nn", "stabilised_high_gain", "rl_torque", NN_SPACE, 60, "0-3",
                                             "tune_out/torque_nn")),
              RowSpec("nn/paper", "analytic", "nn", "paper"),
              RowSpec("computed_torque/paper", "analytic", "computed_torque", "paper"),
              RowSpec("computed_torque/paper, tuned", "tuned", "computed_torque", "paper",
                      tuned="configs/tuned/torque_computed_torque.json",
                      tune_command=_tune_cmd("computed_torque", "paper", "rl_torque", CT_SPACE, 40, "0-3",
                                             "tune_out/torque_computed_torque")),
              RowSpec("residual, zero correction", "baseline", factory="torque_zero_residual")),
        reference="nn_rise/stabilised_high_gain", tuned_reference="nn_rise/stabilised_high_gain, tuned",
        targets=(TargetSpec("residual_mean", 0.9), TargetSpec("scratch_complete"), TargetSpec("bc_complete")),
        note=("Scenario `rl_torque`: the followers command their wheel torques `(τ_R, τ_L)` every 5 ms (held "
              "between samples), noise and disturbances as in Scenario I, the paper's own action level. The "
              "analytic torque laws run at the same 5 ms control period.")),
)


def _zero_residual(env):
    from rise_formation_env import controllers
    from rise_formation_env.learning.residual import ResidualPolicy, zero_correction

    ref = controllers.make("nn_rise", env, variant="stabilised_high_gain", physical_actions=True)
    return ResidualPolicy(ref, zero_correction, (0.3, 0.5), env.action_map.high, action_map=env.action_map)


def _hold(env):
    from rise_formation_env.learning.residual import HoldLeaderPolicy

    return HoldLeaderPolicy(env)


def _torque_zero_residual(env):
    from baselines.torque_track import zero_residual

    return zero_residual(env)


#: ``RowSpec.factory`` -> ``env -> policy``.
FACTORIES: dict[str, Callable[[Any], Any]] = {"zero_residual": _zero_residual, "hold": _hold,
                                              "torque_zero_residual": _torque_zero_residual}


def track(key: str) -> Track:
    """The track named ``key`` (one of :data:`TRACKS`)."""
    for t in TRACKS:
        if t.key == key:
            return t
    raise SystemExit(f"leaderboard: unknown track {key!r}; choose from {[t.key for t in TRACKS]}")


# ---------------------------------------------------------------------------
# numbers of a row
# ---------------------------------------------------------------------------

def _completed(r: Mapping[str, Any]) -> int:
    """Seeds that ran the whole horizon (an episode ended early by a collision or divergence did not)."""
    return len(r["completed_seeds"])


def _mean_err(r: Mapping[str, Any], key: str = "separation_error_m") -> float | None:
    """Mean over followers of a per-follower error (``None`` if a follower has none)."""
    vals = [r["per_follower"][f][key] for f in sorted(r["per_follower"])]
    return None if any(v is None for v in vals) else float(sum(vals) / len(vals))


def _mean_sep(r: Mapping[str, Any]) -> float | None:
    return _mean_err(r, "separation_error_m")


def _seed_spread(r: Mapping[str, Any], key: str) -> float | None:
    """Standard deviation over seeds of the per-seed mean over followers (seeds with every error)."""
    per = []
    for p in r.get("per_seed") or ():
        v = p.get(key) or {}
        if v and all(x is not None for x in v.values()):
            per.append(sum(v.values()) / len(v))
    if len(per) < 2:
        return None
    m = sum(per) / len(per)
    return math.sqrt(sum((x - m) ** 2 for x in per) / len(per))


def _follower_mean(d: Mapping[str, Any] | None) -> float | None:
    if not d:
        return None
    vals = [v for v in d.values() if v is not None]
    return sum(vals) / len(vals) if vals else None


def _least_clearance(r: Mapping[str, Any]) -> float | None:
    mc = r.get("min_clearance_m") or {}
    vals = [v for v in (mc.get("robots"), mc.get("obstacles")) if v is not None]
    return min(vals) if vals else None


def _first_divergence(r: Mapping[str, Any]) -> float | None:
    return min((p["time_s"] for p in r["diverged"]["per_seed"] if p["diverged"] and p["time_s"] is not None),
               default=None)


def _mean_cell(r: Mapping[str, Any], what: str, spread: bool = False) -> str:
    """The mean over followers of the separation (``what`` ``"separation"``) or bearing error of a row:
    for a model with replicate training runs the mean over training seeds with its 95 % bootstrap
    interval, ``"m [lo, hi]"``; else ``"m"`` (``spread``: ``"m ± std over seeds"``)."""
    key = {"separation": "separation_error_m", "bearing": "bearing_error_rad"}[what]
    m = _mean_err(r, key)
    ci = (r.get("replicates") or {}).get(what)
    if ci is not None:
        if m is None:
            return "—"
        if ci.get("low") is None:
            return fixed_text(m)
        return f"{fixed_text(m)} [{fixed_text(ci['low'])}, {fixed_text(ci['high'])}]"
    return mean_std_text(m, _seed_spread(r, key) if spread else None)


def training_seeds_text(r: Mapping[str, Any]) -> str:
    """How many training runs a model row stands for, its shipped run named: ``"3 (shipped `x`, seed 0;
    `x-seed1`, `x-seed2`)"``; ``"1 (seed 0)"`` without replicates; ``"—"`` for a row that is not a model."""
    runs = r.get("runs")
    if not runs:
        return "—" if r.get("meta") is None else "1"

    def seed(run):
        return "seed not recorded" if run["train_seed"] is None else f"seed {run['train_seed']}"

    if len(runs) == 1:
        return f"1 ({seed(runs[0])})"
    return (f"{len(runs)} (shipped `{runs[0]['label']}`, {seed(runs[0])}; "
            + ", ".join(f"`{x['label']}`" for x in runs[1:]) + ")")


def _completed_text(r: Mapping[str, Any]) -> str:
    """``"5/5 complete"``; for a model with replicates ``"15/15 complete (3 training seeds x 5 evaluation
    seeds)"``: 5/5 complete on the mean over training seeds means every run completes every seed."""
    n = len(r["seeds"])
    k = (r.get("replicates") or {}).get("n")
    tail = f" ({k} training seeds × {n // k} evaluation seeds)" if k else ""
    return f"{_completed(r)}/{n} complete{tail}"


def _who(r: Mapping[str, Any]) -> str:
    """A model row's name in a target, ``"`x` (mean over 3 training seeds)"`` when it has replicates."""
    n = (r.get("replicates") or {}).get("n")
    return f"`{r['label']}`" + (f" (mean over {n} training seeds)" if n else "")


def _ratio(x: float | None, y: float | None) -> float | None:
    return None if x is None or not y else x / y


def _ratio_text(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}x"


# ---------------------------------------------------------------------------
# evaluation
# ---------------------------------------------------------------------------

def _models() -> list[str]:
    if not os.path.isdir(MODELS):
        return []
    return sorted(os.path.join(MODELS, d) for d in os.listdir(MODELS)
                  if os.path.isfile(os.path.join(MODELS, d, "meta.json")))


def _install_hint(extra: str) -> str:
    return f'pip install "rise-formation-env[{extra}]"'


def _mpc_missing() -> str | None:
    from rise_formation_env.controllers.mpc import require_osqp

    try:
        require_osqp()
    except ImportError as exc:
        return str(exc)
    return None


#: ``RowSpec.extra`` -> ``() -> None`` when importable, else what is missing.
ROW_EXTRAS: dict[str, Callable[[], str | None]] = {"mpc": _mpc_missing}


def row_extra_missing(spec: RowSpec) -> str | None:
    """Why the extra of an analytic row is not importable here, or ``None`` (no extra, or installed)."""
    return None if spec.extra is None else ROW_EXTRAS[spec.extra]()


def _extra_rows() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for tr in TRACKS:
        for spec in tr.rows:
            if spec.extra and f"{spec.label} ({tr.key})" not in out.get(spec.extra, []):
                out.setdefault(spec.extra, []).append(f"{spec.label} ({tr.key})")
    return out


def required_extras() -> dict[str, list[str]]:
    """``extra -> labels of the rows that need it``: the shipped model rows, and the analytic rows with an
    extra (:attr:`RowSpec.extra`, e.g. the MPC's ``mpc``; the paper's laws need none)."""
    from rise_formation_env.learning.model_folders import model_requirements, read_meta

    out: dict[str, list[str]] = {}
    for folder in _models():
        meta = read_meta(folder)
        out.setdefault(model_requirements(meta)[0] or "?", []).append(meta.name)
    for extra, labels in _extra_rows().items():
        out.setdefault(extra, []).extend(labels)
    return out


def extras_note() -> str:
    """One line per extra the rows need, and whether it is importable here."""
    from rise_formation_env.learning.model_folders import missing_extra, read_meta

    lines = []
    metas = [read_meta(f) for f in _models()]
    analytic = _extra_rows()
    for extra, labels in sorted(required_extras().items()):
        miss = sorted({m for meta in metas if meta.name in labels for m in (missing_extra(meta) or ("", []))[1]})
        if extra in analytic and ROW_EXTRAS[extra]() is not None:
            miss.append(extra)
        state = f"MISSING here ({', '.join(miss)}): {_install_hint(extra)}" if miss else "installed"
        lines.append(f"  extra '{extra}' for {', '.join(labels)}: {state}")
    return "\n".join(lines)


def _not_evaluated(reason: str, **row: Any) -> dict:
    return dict(row, not_evaluated=reason)


def evaluated(rows: list[dict]) -> list[dict]:
    """The rows that were evaluated (not marked ``not_evaluated``)."""
    return [r for r in rows if not r.get("not_evaluated")]


def read_tuned(spec: RowSpec, tr: Track, used: set[int]) -> dict[str, Any]:
    """The tuned file of ``spec``, checked against the track: same controller, variant, scenario and
    overrides (but the episode length), and no tuning seed among the evaluation seeds ``used``.

    Raises:
        FileNotFoundError: no such file.
        SystemExit: the file does not belong to this row or tuned on an evaluation seed.
    """
    path = os.path.join(ROOT, spec.tuned)
    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    want = {"controller": spec.controller, "variant": spec.variant, "scenario": tr.scenario}
    got = {k: data.get(k) for k in want}
    over = {k: v for k, v in (data.get("overrides") or {}).items() if k != "max_cycles"}
    if got != want or over != {k: v for k, v in tr.overrides.items()}:
        raise SystemExit(f"leaderboard: {spec.tuned} tuned {got} with overrides {over}, not the row "
                         f"{spec.label!r} of track {tr.key} ({want}, overrides {dict(tr.overrides)})")
    clash = sorted(set(data.get("seeds") or ()) & used)
    if clash:
        raise SystemExit(f"leaderboard: {spec.tuned}: evaluation seeds {clash} were tuning seeds")
    if not data.get("best_params"):
        raise SystemExit(f"leaderboard: {spec.tuned}: no best gains (every trial failed)")
    return data


def track_problem(tr: Track) -> str | None:
    """Why ``tr`` cannot run in this checkout (its scenario or overrides do not load), or ``None``."""
    from rise_formation_env.sim.config import ConfigError, load_scenario

    try:
        load_scenario(tr.scenario, **dict(tr.overrides))
    except (ConfigError, FileNotFoundError, KeyError, ValueError, TypeError) as exc:
        return f"not evaluated (scenario {tr.scenario!r} with {dict(tr.overrides) or 'no overrides'}: {exc})"
    return None


def _eligible_models(tr: Track) -> list[str]:
    from rise_formation_env.learning.model_folders import read_meta

    return [f for f in _models() if read_meta(f).action_mode == tr.action_mode]


def evaluate_rows(tr: Track, seeds: str, max_cycles: int | None, progress=print) -> list[dict]:
    """Every row of ``tr``: the JSON of ``EvaluationResult`` plus ``label``, ``kind`` and ``meta`` (a
    model's ``meta.json``; for a tuned row its tuned file as ``tuned``).

    A row that cannot be evaluated (its track's scenario, its tuned file or its model's extra missing) holds
    ``not_evaluated`` (the reason, with the install or tune command) instead."""
    import rise_formation_env as rfe
    from rise_formation_env.bench.evaluation import parse_seeds
    from rise_formation_env.learning.model_folders import load_policy, missing_extra, read_meta

    kw = dict(tr.overrides)
    if max_cycles is not None:
        kw["max_cycles"] = max_cycles
    used = set(parse_seeds(seeds))
    problem = track_problem(tr)
    rows: list[dict] = []
    for spec in tr.rows:
        head = dict(label=spec.label, kind=spec.kind, meta=None)
        if problem:
            rows.append(_not_evaluated(problem, **head))
            continue
        params: dict[str, Any] = {}
        if spec.kind == "tuned":
            try:
                data = read_tuned(spec, tr, used)
            except FileNotFoundError:
                rows.append(_not_evaluated(f"not evaluated (no tuned gains: {spec.tuned} is missing; "
                                           f"`{spec.tune_command}` writes it as best.json in its --out folder)", **head))
                continue
            params = dict(data.get("fixed_params") or {}, **data["best_params"])
            head.update(tuned=data, tuned_path=spec.tuned)
        elif spec.kind == "analytic":
            params = dict(spec.params)
            if row_extra_missing(spec):
                why = f"not evaluated (needs the '{spec.extra}' extra: {_install_hint(spec.extra)})"
                progress(f"  [{tr.key}] {spec.label}: {why}")
                rows.append(_not_evaluated(why, extra_missing=True, **head))
                continue
        progress(f"  [{tr.key}] {spec.label}")
        target = FACTORIES[spec.factory] if spec.kind == "baseline" else spec.controller
        extra = {} if spec.kind == "baseline" else {"variant": spec.variant, "params": params}
        r = json.loads(rfe.evaluate(target, tr.scenario, seeds=seeds, keep_histories=False, **extra, **kw).to_json())
        rows.append(dict(r, **head))
    model_rows: dict[str, dict] = {}
    for folder in _eligible_models(tr):
        meta = read_meta(folder)
        clash = _train_seed_clash(meta, used)
        if clash:
            raise SystemExit(f"leaderboard: {folder}: evaluation seeds {sorted(clash)} were training seeds")
        head = dict(label=meta.name, kind=meta.kind, meta=meta.to_dict(), folder=folder)
        if problem:
            model_rows[folder] = _not_evaluated(problem, **head)
            continue
        miss = missing_extra(meta)
        if miss:
            why = f"not evaluated (needs the '{miss[0]}' extra: {_install_hint(miss[0])})"
            progress(f"  [{tr.key}] {meta.name} ({meta.kind}/{meta.algorithm}): {why}")
            model_rows[folder] = _not_evaluated(why, **head)
            continue
        progress(f"  [{tr.key}] {meta.name} ({meta.kind}/{meta.algorithm})")
        try:
            r = json.loads(rfe.evaluate(load_policy(folder), tr.scenario, seeds=seeds, keep_histories=False,
                                        **kw).to_json())
        except ImportError as exc:  # e.g. an installed but incompatible release of the extra
            why = f"not evaluated ({exc})"
            progress(f"  [{tr.key}] {meta.name}: {why}")
            model_rows[folder] = _not_evaluated(why, **head)
            continue
        model_rows[folder] = dict(r, **head)
    return rows + group_model_rows(model_rows)


def group_model_rows(model_rows: Mapping[str, dict]) -> list[dict]:
    """One row per model from the rows of its training runs (``folder -> row``, each a model folder's):
    a model without replicates keeps its row; one with replicates (``meta.json`` ``replicate_of``,
    :mod:`baselines.replicates`) gets :func:`baselines.replicates.aggregate` of its runs' rows, the mean
    over training seeds with bootstrap intervals, under the shipped run's label, kind, ``meta`` and
    ``folder``. Every row gets ``runs``: ``[{label, folder, meta, train_seed}]`` of its training runs,
    the shipped one first. A model with a run that was not evaluated is not evaluated (that run's reason)."""
    from baselines import replicates
    from rise_formation_env.learning.model_folders import ModelMeta

    groups = replicates.group_folders(list(model_rows), lambda f: ModelMeta.from_dict(model_rows[f]["meta"]))
    out = []
    for g in groups:
        rows = [model_rows[r.folder] for r in g.runs]
        runs = [dict(label=r.meta.name, folder=r.folder, meta=model_rows[r.folder]["meta"], train_seed=r.train_seed)
                for r in g.runs]
        head = {k: rows[0][k] for k in ("label", "kind", "meta", "folder")}
        bad = next((x for x in rows if x.get("not_evaluated")), None)
        if len(rows) == 1 or bad is not None:
            row = dict(rows[0]) if bad is None else _not_evaluated(
                bad["not_evaluated"] + ("" if bad is rows[0] else f" (training run `{bad['label']}`)"), **head)
        else:
            row = dict(replicates.aggregate(rows, [r.train_seed for r in g.runs], [r.meta.name for r in g.runs]),
                       **head)
        out.append(dict(row, runs=runs))
    return out


def robustness(tr: Track, rows: list[dict], seeds: str, max_cycles: int | None) -> str:
    """The reference, the tuned row and every model of ``tr`` on further unseen seeds."""
    import rise_formation_env as rfe
    from baselines import replicates
    from rise_formation_env.bench.evaluation import parse_seeds
    from rise_formation_env.learning.model_folders import load_policy, read_meta

    kw = dict(tr.overrides)
    if max_cycles is not None:
        kw["max_cycles"] = max_cycles
    used = set(parse_seeds(seeds))
    t = [f"| policy | completed on seeds {seeds} | diverged (first at) | mean separation (m) | "
         f"mean bearing (rad) | separation vs tuned |", "|---|---|---|---|---|---|"]
    keep = [r for r in rows if r["label"] in (tr.reference, tr.tuned_reference) or r["meta"] is not None]
    results: list[tuple[dict, dict | None]] = []
    for r in keep:
        if r.get("not_evaluated"):
            results.append((r, None))
            continue
        if r["meta"] is None:
            spec = next(s for s in tr.rows if s.label == r["label"])
            params = {}
            if spec.kind == "tuned":
                data = read_tuned(spec, tr, used)
                params = dict(data.get("fixed_params") or {}, **data["best_params"])
            res = rfe.evaluate(spec.controller, tr.scenario, seeds=seeds, variant=spec.variant, params=params,
                               keep_histories=False, **kw)
        else:  # every training run of the model (its replicates too), one row as in the summary
            runs = r.get("runs") or [dict(label=r["label"], folder=r["folder"], train_seed=None)]
            got = []
            for run in runs:
                if _train_seed_clash(read_meta(run["folder"]), used):
                    raise SystemExit(f"leaderboard: {run['folder']}: robustness seeds overlap its training seeds")
                got.append(json.loads(rfe.evaluate(load_policy(run["folder"]), tr.scenario, seeds=seeds,
                                                   keep_histories=False, **kw).to_json()))
            results.append((r, got[0] if len(got) == 1 else replicates.aggregate(
                got, [run["train_seed"] for run in runs], [run["label"] for run in runs])))
            continue
        results.append((r, json.loads(res.to_json())))
    tuned = next((d for r, d in results if r["label"] == tr.tuned_reference), None)
    tuned_mean = None if tuned is None else _mean_sep(tuned)
    for r, d in results:
        if d is None:
            t.append(f"| {r['label']} | {r['not_evaluated']} | | | | |")
            continue
        first = _first_divergence(d)
        m = _mean_sep(d)
        t.append(f"| {r['label']} | {_completed(d)}/{len(d['seeds'])} | {d['diverged']['count']}"
                 f"{'' if first is None else f' ({first:.1f} s)'} | {_mean_cell(d, 'separation')} | "
                 f"{_mean_cell(d, 'bearing')} | {_ratio_text(_ratio(m, tuned_mean))} |")
    return "\n".join(t)


def _train_seed_clash(meta: Any, used: set[int]) -> set[int]:
    """Evaluation seeds inside the training seed range written in ``meta.train_seeds`` (the first range
    that is not the evaluation seeds' own)."""
    m = re.search(r"(?<!evaluation )seeds (\d+)-(\d+)", meta.train_seeds)
    if not m:
        return set()
    lo, hi = int(m.group(1)), int(m.group(2))
    return {s for s in used if lo <= s <= hi}


# ---------------------------------------------------------------------------
# targets
# ---------------------------------------------------------------------------

def _by_label(rows: list[dict], label: str | None) -> dict | None:
    r = next((r for r in rows if r["label"] == label), None)
    return None if r is None or r.get("not_evaluated") else r


def _against(tr: Track, rows: list[dict]) -> tuple[dict | None, str]:
    """The row the targets compare with (the tuned row; the paper-gain reference when it is missing)."""
    tuned = _by_label(rows, tr.tuned_reference)
    if tuned is not None:
        return tuned, f"the tuned `{tr.tuned_reference}`"
    return _by_label(rows, tr.reference), f"`{tr.reference}` (no tuned row evaluated)"


def _check_scratch_per_follower(tr, rows, learned, base, name, spec):
    out = []
    scratch = [r for r in learned if r["kind"] == "sb3"]
    paper = _by_label(rows, tr.reference)
    what = f"5/5 complete, separation <= {spec.ratio:g}x {name} for every follower"
    if not scratch:
        return [(f"from-scratch PPO/SAC: {what}", False, "no from-scratch model is shipped")]
    for r in scratch:
        n = len(r["seeds"])
        ratios = {f: _ratio(v["separation_error_m"], base["per_follower"][f]["separation_error_m"])
                  for f, v in r["per_follower"].items()}
        ok = _completed(r) == n and all(x is not None and x <= spec.ratio for x in ratios.values())
        ev = f"{_completed_text(r)}; separation / tuned: " + ", ".join(
            f"{f} {_ratio_text(x)}" for f, x in sorted(ratios.items()))
        if paper is not None and paper is not base:
            ev += f" (mean vs paper gains {_ratio_text(_ratio(_mean_sep(r), _mean_sep(paper)))})"
        out.append((f"from-scratch {_who(r)}: {what}", ok, ev))
    return out


def _check_residual_mean(tr, rows, learned, base, name, spec):
    res = [r for r in learned if r["kind"] == "residual"]
    what = f"5/5 complete, mean separation over F1..F5 <= {spec.ratio:g}x {name}"
    if not res:
        return [(f"residual: {what}", False, "no residual model is shipped for this track")]
    out = []
    ref_mean = _mean_sep(base)
    paper = _by_label(rows, tr.reference)
    for r in res:
        n, m = len(r["seeds"]), _mean_sep(r)
        ratio = _ratio(m, ref_mean)
        ok = _completed(r) == n and ratio is not None and ratio <= spec.ratio
        ev = (f"{_completed_text(r)}; mean separation {_mean_cell(r, 'separation')} m vs "
              f"{mean_std_text(ref_mean)} m = {'—' if ratio is None else f'{ratio:.3f}x'}")
        if paper is not None and paper is not base:
            ev += f" (vs paper gains {_ratio_text(_ratio(m, _mean_sep(paper)))})"
        out.append((f"residual {_who(r)}: {what}", ok, ev))
    return out


def _check_complete(kind: str, title: str):
    def check(tr, rows, learned, base, name, spec):
        got = [r for r in learned if r["kind"] == kind]
        if not got:
            return [(f"{title}: 5/5 complete", False, f"no {title} model is shipped for this track")]
        out = []
        for r in got:
            n, m = len(r["seeds"]), _mean_sep(r)
            ev = f"{_completed_text(r)}; mean separation {_ratio_text(_ratio(m, _mean_sep(base)))} {name}"
            out.append((f"{title} {_who(r)}: 5/5 complete", _completed(r) == n, ev))
        return out
    return check


def _check_marl_mean(tr, rows, learned, base, name, spec):
    """Every multi-agent trainer's model (BenchMARL MAPPO, IPPO, MASAC; RLlib PPO): 5/5 complete, mean
    separation over the followers within ``ratio`` of the track's paper-gain reference row (not the tuned
    one); a model with replicate training runs is judged on the mean over its training seeds."""
    paper = _by_label(rows, tr.reference)
    got = [r for r in learned if r["kind"] in ("benchmarl", "rllib")]
    what = f"5/5 complete, mean separation <= {spec.ratio:g}x `{tr.reference}`"
    if not got:
        return [(f"BenchMARL / RLlib: {what}", False, "no BenchMARL or RLlib model is shipped for this track")]
    trainer = {"benchmarl": "BenchMARL", "rllib": "RLlib"}
    if paper is None:
        return [(f"{trainer[r['kind']]} {_who(r)}: {what}", None, "not evaluated: no reference row") for r in got]
    out = []
    for r in got:
        n, m = len(r["seeds"]), _mean_sep(r)
        ratio = _ratio(m, _mean_sep(paper))
        ok = _completed(r) == n and ratio is not None and ratio <= spec.ratio
        ev = (f"{_completed_text(r)}; mean separation {mean_std_text(m)} m vs "
              f"{mean_std_text(_mean_sep(paper))} m = {'—' if ratio is None else f'{ratio:.3f}x'}")
        out.append((f"{trainer[r['kind']]} {_who(r)} ({r['meta']['algorithm']}): {what}", ok, ev))
    return out


def _check_best_both(tr, rows, learned, base, name, spec):
    """The best learned policy (least mean separation + bearing among the complete ones) within ``ratio``
    of ``base`` on the mean separation AND the mean bearing error, 5/5 complete."""
    what = (f"the best learned policy <= {spec.ratio:g}x {name} on mean separation and on mean bearing error, "
            "5/5 complete")
    full = [r for r in learned if _completed(r) == len(r["seeds"]) and _mean_sep(r) is not None
            and _mean_err(r, "bearing_error_rad") is not None]
    if not full:
        return [(what, False, "no learned policy completed every seed" if learned else "no learned policy")]
    bs, bb = _mean_sep(base), _mean_err(base, "bearing_error_rad")

    def score(r):
        return (_mean_sep(r) or 0.0) / bs + (_mean_err(r, "bearing_error_rad") or 0.0) / bb

    best = min(full, key=score)
    rs, rb = _ratio(_mean_sep(best), bs), _ratio(_mean_err(best, "bearing_error_rad"), bb)
    ok = rs is not None and rb is not None and rs <= spec.ratio and rb <= spec.ratio
    ev = (f"best {_who(best)}: {_completed_text(best)}; separation "
          f"{_mean_cell(best, 'separation')} m vs {fixed_text(bs)} m = {_ratio_text(rs)}, bearing "
          f"{_mean_cell(best, 'bearing')} rad vs {fixed_text(bb)} rad = {_ratio_text(rb)}")
    if not ok:
        miss = [w for w, x in (("separation", rs), ("bearing", rb)) if x is None or x > spec.ratio]
        ev += f"; missed on {' and '.join(miss)}"
    return [(what, ok, ev)]


#: ``TargetSpec.check`` -> ``(track, rows, learned rows, compared row, its name, spec) -> [(target, met, evidence)]``.
TARGET_CHECKS: dict[str, Callable[..., list[tuple[str, bool | None, str]]]] = {
    "scratch_per_follower": _check_scratch_per_follower,
    "residual_mean": _check_residual_mean,
    "bc_complete": _check_complete("bc", "behaviour-cloned"),
    "scratch_complete": _check_complete("sb3", "from-scratch"),
    "best_both": _check_best_both,
    "marl_mean": _check_marl_mean,
}


def targets(tr: Track, rows: list[dict]) -> list[tuple[str, bool | None, str]]:
    """The targets of ``tr``: ``(target, met, evidence)``, computed from the rows (``met`` is ``None``
    when the row or its comparison row was not evaluated). Stated against the track's tuned row."""
    base, name = _against(tr, rows)
    out = [(f"`{r['label']}` ({r['kind']}): its targets", None, r["not_evaluated"])
           for r in rows if r.get("not_evaluated") and r["kind"] != "tuned" and not r.get("extra_missing")]
    if base is None:
        return out + [(f"{s.check}", None, "not evaluated: no reference row") for s in tr.targets]
    learned = [r for r in evaluated(rows) if r["meta"] is not None]
    for spec in tr.targets:
        out += TARGET_CHECKS[spec.check](tr, rows, learned, base, name, spec)
    return out


def budget_targets(all_rows: Sequence[dict]) -> list[tuple[str, bool | None, str]]:
    """Every shipped model trains, and every tuning ran, in <= 30 min wall (``meta.json``, tuned files)."""
    out, seen = [], set()
    for r in all_rows:
        if r["meta"] is not None and r["label"] not in seen:
            seen.add(r["label"])
            runs = r.get("runs") or [dict(label=r["label"], meta=r["meta"])]
            walls = [run["meta"]["train_wall_time_s"] for run in runs]
            w = max(walls)
            if len(runs) == 1:
                out.append((f"`{r['label']}` trains in <= 30 min wall (meta.json)", w <= WALL_LIMIT_S,
                            f"{w:.0f} s = {w / 60:.1f} min"))
            else:
                out.append((f"`{r['label']}` trains in <= 30 min wall, every training seed (meta.json)",
                            w <= WALL_LIMIT_S, f"longest {w:.0f} s = {w / 60:.1f} min; " + ", ".join(
                                f"`{run['label']}` {x:.0f} s" for run, x in zip(runs, walls))))
        elif r.get("tuned") is not None and r.get("tuned_path") not in seen:
            seen.add(r.get("tuned_path"))
            w = r["tuned"].get("wall_time_s")
            out.append((f"tuning of `{r['label']}` (`{r.get('tuned_path')}`) runs in <= 30 min wall",
                        None if w is None else w <= WALL_LIMIT_S,
                        "wall time not recorded" if w is None else f"{w:.0f} s = {w / 60:.1f} min"))
    return out


# ---------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------

def _budget_text(r: Mapping[str, Any]) -> str:
    if r["meta"]:
        mt = r["meta"]
        return f"{mt['agent_steps']:,} agent-steps, {mt['train_wall_time_s'] / 60:.1f} min"
    if r.get("tuned") is not None:
        b, w = r["tuned"].get("budget") or {}, r["tuned"].get("wall_time_s")
        steps = f"{b['agent_steps']:,} agent-steps" if b.get("agent_steps") else f"{r['tuned']['trials']} trials"
        return f"tuned: {steps}" + ("" if w is None else f", {w / 60:.1f} min")
    return "— (analytic)" if r["kind"] == "analytic" else "— (no training)"


def _kind_text(r: Mapping[str, Any]) -> str:
    return r["kind"] if not r["meta"] else r["kind"] + "/" + r["meta"]["algorithm"]


def tables(tr: Track, rows: list[dict]) -> dict[str, str]:
    """Markdown tables of one track: ``summary``, ``separation``, ``bearing``, ``targets``."""
    ev = evaluated(rows)
    followers = sorted(ev[0]["per_follower"]) if ev else []
    base, _ = _against(tr, rows)
    bs = None if base is None else _mean_sep(base)
    bb = None if base is None else _mean_err(base, "bearing_error_rad")
    head = ("| policy | kind | completed | diverged (first at) | collisions | least clearance (m) "
            "| mean separation (m) | mean bearing (rad) | vs tuned: separation, bearing | saturation (s) "
            "| RMS wheel torque (N m) | training or tuning budget | training seeds |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        if r.get("not_evaluated"):
            lines.append(f"| {r['label']} | {_kind_text(r)} | {r['not_evaluated']} |" + " |" * 9
                         + f" {training_seeds_text(r)} |")
            continue
        n, d = len(r["seeds"]), r["diverged"]
        first = _first_divergence(r)
        ms, mb = _mean_sep(r), _mean_err(r, "bearing_error_rad")
        sat = _follower_mean(r.get("saturation_time_s"))
        eff = _follower_mean((r.get("control_effort") or {}).get("rms_wheel_torque_Nm"))
        lines.append(
            f"| {r['label']} | {_kind_text(r)} | {_completed(r)}/{n} | {d['count']}/{n}"
            f"{'' if first is None else f' ({first:.1f} s)'} | {r['collisions']['total']} | "
            f"{fixed_text(_least_clearance(r), 3)} | "
            f"{_mean_cell(r, 'separation', spread=True)} | {_mean_cell(r, 'bearing', spread=True)} | "
            f"{_ratio_text(_ratio(ms, bs))}, {_ratio_text(_ratio(mb, bb))} | {fixed_text(sat, 3)} | "
            f"{fixed_text(eff, 1)} | {_budget_text(r)} | {training_seeds_text(r)} |")
    out = {"summary": "\n".join(lines)}
    for key, name in (("separation", "separation_error_m"), ("bearing", "bearing_error_rad")):
        t = ["| policy | " + " | ".join(followers) + " |", "|---|" + "---|" * len(followers)]
        for r in rows:
            if r.get("not_evaluated"):
                t.append(f"| {r['label']} | {r['not_evaluated']} |" + " |" * max(len(followers) - 1, 0))
                continue
            pf = r["per_follower"]
            t.append(f"| {r['label']} | "
                     + " | ".join(mean_std_text(pf[f][name], pf[f].get(name + "_std")) for f in followers) + " |")
        out[key] = "\n".join(t)
    out["targets"] = targets_table(targets(tr, rows))
    return out


def targets_table(items: Sequence[tuple[str, bool | None, str]]) -> str:
    tg = ["| target | met | measured |", "|---|---|---|"]
    for what, ok, ev in items:
        tg.append(f"| {what} | {'not evaluated' if ok is None else '**met**' if ok else '**missed**'} | {ev} |")
    return "\n".join(tg)


def tuning_budgets(all_rows: Sequence[dict]) -> str:
    """One line per tuned row: gains, seeds, budget, wall time and the command that wrote its file."""
    t = ["| row | scenario | file | tuned gains | tuning seeds | trials × seeds × samples × agents | wall time "
         "| command |", "|---|---|---|---|---|---|---|---|"]
    seen = set()
    for r in all_rows:
        d = r.get("tuned")
        if d is None or (r["label"], d["scenario"], json.dumps(d.get("overrides"))) in seen:
            continue
        seen.add((r["label"], d["scenario"], json.dumps(d.get("overrides"))))
        b = d.get("budget") or {}
        gains = ", ".join(f"{k} = {v:.4g}" for k, v in d["best_params"].items())
        seeds = d["seeds"]
        seed_text = f"{min(seeds)}-{max(seeds)}" if seeds == list(range(min(seeds), max(seeds) + 1)) else str(seeds)
        over = {k: v for k, v in (d.get("overrides") or {}).items()}
        steps = (f"{b['trials']} × {b['seeds']} × {b['episode_samples']} × {b['agents']} = {b['agent_steps']:,}"
                 if b.get("agent_steps") else f"{d['trials']} trials")
        w = d.get("wall_time_s")
        t.append(f"| {r['label']} | {d['scenario']}{f' {over}' if over else ''} | `{r.get('tuned_path', '')}` | "
                 f"{gains} | {seed_text} | {steps} | {'—' if w is None else f'{w:.0f} s'} | `{d['command']}` |")
    return "\n".join(t)


def learning_curves(rows: list[dict], path: str) -> str | None:
    """One panel per shipped model from its ``progress.csv``: episode return vs agent-steps (RL),
    training loss vs epoch (behaviour cloning)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    learned = [r for r in rows if r["meta"] is not None and os.path.isfile(os.path.join(r["folder"], "progress.csv"))]
    if not learned:
        return None
    fig, axes = plt.subplots(1, len(learned), figsize=(4.2 * len(learned), 3.2), squeeze=False)
    for ax, r in zip(axes[0], learned):
        runs = [run for run in (r.get("runs") or [r]) if os.path.isfile(os.path.join(run["folder"], "progress.csv"))]
        for run in runs:  # the shipped run first (solid), its replicates thinner
            with open(os.path.join(run["folder"], "progress.csv"), newline="", encoding="utf-8") as fh:
                data = list(csv.DictReader(fh))
            seed = run.get("train_seed")
            style = dict(lw=1.5 if run is runs[0] else 0.8, alpha=1.0 if run is runs[0] else 0.7,
                         label=f"seed {'?' if seed is None else seed}" + (" (shipped)" if run is runs[0] else ""))
            if r["kind"] == "bc":
                x = [int(d["epoch"]) for d in data]
                y = [float(d["train/loss"]) for d in data]
                ax.semilogy(x, y, "o-", ms=3 if run is runs[0] else 2, **style)
                ax.set_xlabel("epoch")
                ax.set_ylabel("MSE of the scaled command")
            else:
                pts = [(int(float(d["time/total_timesteps"])), float(d["rollout/ep_rew_mean"])) for d in data
                       if d.get("rollout/ep_rew_mean") not in (None, "")]
                ax.plot([p[0] for p in pts], [p[1] for p in pts], **style)
                ax.set_xlabel("agent-steps")
                ax.set_ylabel("training episode return")
        if len(runs) > 1:
            ax.legend(fontsize=7)
        mt = r["meta"]
        ax.set_title(f"{r['label']} ({mt['kind']}/{mt['algorithm']}, {mt['train_wall_time_s'] / 60:.1f} min"
                     + (f", {len(runs)} training seeds" if len(runs) > 1 else "") + ")", fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def curve_notes(rows: list[dict]) -> str:
    """One computed sentence per RL model: the training return and episode length at the end vs the best."""
    out = []
    for r in rows:
        if r["meta"] is None or r["kind"] == "bc" or not os.path.isfile(os.path.join(r["folder"], "progress.csv")):
            continue
        with open(os.path.join(r["folder"], "progress.csv"), newline="", encoding="utf-8") as fh:
            data = [d for d in csv.DictReader(fh) if d.get("rollout/ep_rew_mean") not in (None, "")]
        if not data:
            continue
        best = max(data, key=lambda d: float(d["rollout/ep_rew_mean"]))
        last = data[-1]
        out.append(f"`{r['label']}`: training episode return {float(last['rollout/ep_rew_mean']):.1f} and length "
                   f"{float(last['rollout/ep_len_mean']):.0f} samples at the end "
                   f"({int(float(last['time/total_timesteps'])):,} agent-steps); best "
                   f"{float(best['rollout/ep_rew_mean']):.1f} (length {float(best['rollout/ep_len_mean']):.0f}) at "
                   f"{int(float(best['time/total_timesteps'])):,} agent-steps.")
    if not out:
        return ""
    return ("Training episodes are stochastic (exploration noise) and end early when they diverge, so a falling "
            "return with a shorter length means more training episodes ended early; the tables score the "
            "deterministic policy of the final model.\n\n" + "\n".join(f"- {x}" for x in out))


def write_readme_block(path: str, text: str) -> None:
    """Replace the README's ``leaderboard`` block with ``text`` (its header already names the command)."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
    from readme_block import replace_block

    replace_block(path, "leaderboard", text)


#: What a row with replicate training runs shows (the text of every track that has one).
REPLICATES_NOTE = (
    "A model trained from several training seeds is one row: the shipped model folder `<name>` (training "
    "seed 0, named as trained, not the best run picked afterwards) and its replicates `<name>-seed<k>`, "
    "trained with the same command and `--seed k` (each `meta.json` has `train_seed` and `replicate_of`). "
    "Its row shows the mean over training seeds (each run's mean over its completed evaluation seeds, "
    "averaged over the runs) with a 95 % stratified-bootstrap percentile interval in brackets (the training "
    "runs resampled within each evaluation seed, as rliable does with its tasks; 10,000 samples; with three "
    "runs the interval only reflects the spread of those three), and the per-follower tables show the mean ± "
    "the standard deviation over training seeds. Its counts (completed, diverged, collisions) are over "
    "every (training seed, evaluation seed) episode. The targets are judged on these means, so a target "
    "that asks for 5/5 completed episodes holds only if every training run completes every seed. "
    "Below, each run by itself, and the interquartile mean (IQM, rliable's aggregate: the mean of the middle "
    "half of the episodes, an episode that ended early counted as an infinite error) with its interval. "
    "Rows of a single run state 1 training seed.")


def replicate_table(rows: Sequence[dict]) -> str:
    """One line per training run of every model row with replicates (empty without any): its completed
    episodes and mean errors, then the model's mean and IQM over training seeds with their intervals."""
    t = ["| model | training run | training seed | completed | mean separation (m) | mean bearing (rad) |",
         "|---|---|---|---|---|---|"]
    any_rep = False
    for r in rows:
        rep = r.get("replicates")
        if not rep or r.get("not_evaluated"):
            continue
        any_rep = True
        for i, run in enumerate(rep["runs"]):
            t.append(f"| {r['label']} | `{run['name']}`{' (shipped)' if i == 0 else ''} | "
                     f"{'—' if run['train_seed'] is None else run['train_seed']} | {run['completed']}/{run['seeds']} | "
                     f"{fixed_text(run['separation_m'])} | {fixed_text(run['bearing_rad'])} |")

        def iv(d, a, lo, hi):
            if d.get(a) is None:
                return "∞ (more than a quarter of the episodes ended early)" if a == "iqm" else "—"
            return fixed_text(d[a]) + ("" if d.get(lo) is None else f" [{fixed_text(d[lo])}, {fixed_text(d[hi])}]")

        sep, brg = rep["separation"], rep["bearing"]
        t.append(f"| {r['label']} | **mean over {rep['n']} training seeds** | | {_completed(r)}/{len(r['seeds'])} | "
                 f"{iv(sep, 'mean', 'low', 'high')} | {iv(brg, 'mean', 'low', 'high')} |")
        t.append(f"| {r['label']} | IQM over {len(r['seeds'])} episodes | | | {iv(sep, 'iqm', 'iqm_low', 'iqm_high')} | "
                 f"{iv(brg, 'iqm', 'iqm_low', 'iqm_high')} |")
    return "\n".join(t) if any_rep else ""


def track_section(tr: Track, rows: list[dict], seeds: str, robust: str, robust_seeds: str) -> list[str]:
    """The markdown of one track: note, targets, summary, per-follower tables, robustness."""
    t = tables(tr, rows)
    _, name = _against(tr, rows)
    against = (f"Targets are stated against {name}; the ratios in the summary are to that row "
               "(separation, bearing).")
    reps = replicate_table(rows)
    return [f"## {tr.title}", tr.note, against,
            "### Targets", t["targets"],
            "### Summary", t["summary"],
            *(["### Training seeds", REPLICATES_NOTE, reps] if reps else []),
            "### Separation error per follower (m)", t["separation"],
            "### Bearing error per follower (rad)", t["bearing"],
            *(["### Robustness: further unseen seeds",
               f"The reference, the tuned row and the learned models on seeds {robust_seeds} (not training or "
               "tuning seeds either; the targets above use the leaderboard seeds only).", robust] if robust else [])]


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="docs/leaderboard.md", help="the leaderboard file (default docs/leaderboard.md)")
    p.add_argument("--figure", default=None, help="learning-curve PNG (default: figures/learning_curves.png beside --out)")
    p.add_argument("--readme", default=None, help="also rewrite this README's leaderboard block")
    p.add_argument("--tracks", default=",".join(t.key for t in TRACKS),
                   help=f"comma-separated tracks (default all: {', '.join(t.key for t in TRACKS)})")
    p.add_argument("--seeds", default="100-104", help="evaluation seeds (never training or tuning seeds; default 100-104)")
    p.add_argument("--max-cycles", type=int, default=None, help="shorter episodes (smoke tests only)")
    p.add_argument("--robustness-seeds", default="105-119",
                   help="further unseen seeds for the reference, tuned and learned rows of the tracks that "
                        "have a robustness table ('' for none)")
    args = p.parse_args(argv)
    from rise_formation_env.learning.model_folders import source_commit

    try:  # the learned rows' small networks: one torch thread (torch's default is ~10x slower on 2 cores)
        import torch
        torch.set_num_threads(1)
    except ImportError:  # no 'rl' extra: the learned rows are marked "not evaluated"
        pass

    t0 = time.perf_counter()
    command = "python baselines/leaderboard.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    commit = source_commit(HERE)
    chosen = [track(k.strip()) for k in args.tracks.split(",") if k.strip()]
    print(f"leaderboard: tracks {', '.join(t.key for t in chosen)}, seeds {args.seeds}")
    print("the rows need these extras (the paper's analytic laws none):\n" + extras_note())
    per_track: list[tuple[Track, list[dict]]] = []
    sections: list[str] = []
    for tr in chosen:
        rows = evaluate_rows(tr, args.seeds, args.max_cycles)
        per_track.append((tr, rows))
        robust = (robustness(tr, rows, args.robustness_seeds, args.max_cycles)
                  if tr.robustness and args.robustness_seeds and not track_problem(tr) else "")
        sections += track_section(tr, rows, args.seeds, robust, args.robustness_seeds)
    all_rows = [r for _, rows in per_track for r in rows]
    skipped = [(tr, r) for tr, rows in per_track for r in rows if r.get("not_evaluated")]
    fig = args.figure or os.path.join(os.path.dirname(os.path.abspath(args.out)), "figures", "learning_curves.png")
    models_once = list({r["label"]: r for r in all_rows if r["meta"] is not None
                        and not r.get("not_evaluated")}.values())
    fig_written = learning_curves(models_once, fig)
    rel_fig = os.path.relpath(fig, os.path.dirname(os.path.abspath(args.out))) if fig_written else None
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    header = (f"*Generated by `{command}` at source commit `{commit}` on {stamp} ({os.cpu_count()} CPUs); "
              "do not edit by hand.*")
    seeds_note = (f"Evaluation seeds {args.seeds}: neither training nor tuning used them (each model's training "
                  "seeds are in its `meta.json`, each tuned row's in its file; both in the budget tables below). "
                  "Errors: steady-state means (last half of the run) of the absolute separation error "
                  "`|L_d − L|` (m) and bearing error `|Ψ_d − Ψ|` (rad), ± the standard deviation over seeds "
                  "(in the summary: of each seed's mean over the followers); a diverged seed has no errors "
                  "and is excluded from the means. A model trained from several training seeds is one row "
                  "showing the mean over training seeds with its 95 % bootstrap interval in brackets, its "
                  "targets judged on that mean (each track's \"Training seeds\" table lists the runs). "
                  "Saturation: mean time per follower at the wheel-torque bound (s); RMS wheel torque: mean "
                  "over the followers.")
    tuned_note = ("Tuned rows: the same controller with gains found by `rise-formation tune` (Optuna TPE, "
                  "objective = mean separation (m) + mean bearing error (rad) over the followers, a diverged or "
                  "colliding trial a hard failure) on training seeds of the track's scenario only, within a "
                  "budget comparable to a learned model's (agent-steps = trials × seeds × control samples × "
                  "agents, and wall time, beside the models' in the tables). The gains are read from the tuned "
                  "file in `configs/tuned/`; regenerating the leaderboard never retunes.")
    budgets = ["| model | trained on | training seeds | agent-steps | wall time | command |",
               "|---|---|---|---|---|---|"]
    for m in (run["meta"] for r in models_once for run in (r.get("runs") or [r])):
        budgets.append(f"| {m['name']} | {m['scenario']} | {m['train_seeds']} | {m['agent_steps']:,} | "
                       f"{m['train_wall_time_s']:.0f} s | `{m['command']}` |")
    machine = ("Wall times were measured on a 2-core machine shared with other jobs, so they are upper bounds "
               "(each `meta.json` records the load average at the end of training).")
    overview = overview_table(per_track)
    doc = "\n\n".join([
        "# Leaderboard: learned policies against the analytic controllers, by track", header, seeds_note,
        tuned_note, "## Overview", overview,
        "## Budgets (all tracks)", targets_table(budget_targets(all_rows)),
        *sections,
        "## Tuning budgets", tuning_budgets(all_rows),
        "## Training budgets", "\n".join(budgets), machine,
        ("## Learning curves\n\n" + f"![learning curves]({rel_fig})\n\nFrom each model's `progress.csv` "
         "(SB3's CSV log; for behaviour cloning the training loss per epoch).\n\n" + curve_notes(models_once))
        if rel_fig else "",
        f"Regenerate: `{command}` ({time.perf_counter() - t0:.0f} s).",
    ]).rstrip() + "\n"
    from baselines.generalisation import generalisation_section  # the held-out test set (its own module)

    doc += generalisation_section(_models(), args.seeds, args.max_cycles, command=command)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write(doc)
    print(f"wrote {args.out}" + (f", {fig}" if fig_written else ""))
    if skipped:
        print(f"leaderboard: {len(skipped)} row(s) not evaluated, marked so in {args.out} (incomplete): "
              + "; ".join(f"[{tr.key}] {r['label']}: {r['not_evaluated']}" for tr, r in skipped), file=sys.stderr)
    if args.readme:
        rel = os.path.relpath(args.out, os.path.dirname(os.path.abspath(args.readme)))
        block = "\n\n".join([header, seeds_note, overview,
                             f"Per-track targets, per-follower errors, budgets and learning curves: [{rel}]({rel})."])
        write_readme_block(args.readme, block)
        print(f"wrote the leaderboard block of {args.readme}")
    return doc


def overview_table(per_track: Sequence[tuple[Track, list[dict]]]) -> str:
    """One line per track: its paper-gain and tuned rows, its best learned row, and its targets met."""
    t = ["| track | scenario | paper gains: separation, bearing | tuned: separation, bearing | best learned "
         "(complete): separation, bearing | vs tuned | targets met |", "|---|---|---|---|---|---|---|"]

    def pair(r):
        return "—" if r is None else (f"{fixed_text(_mean_sep(r))} m, "
                                      f"{fixed_text(_mean_err(r, 'bearing_error_rad'))} rad")

    for tr, rows in per_track:
        problem = track_problem(tr)
        if problem:
            t.append(f"| {tr.title} | `{tr.scenario}` | {problem} | | | | |")
            continue
        paper, tuned = _by_label(rows, tr.reference), _by_label(rows, tr.tuned_reference)
        base = tuned or paper
        full = [r for r in evaluated(rows) if r["meta"] is not None and _completed(r) == len(r["seeds"])
                and _mean_sep(r) is not None and _mean_err(r, "bearing_error_rad") is not None]
        best = None
        if full and base is not None:
            best = min(full, key=lambda r: _mean_sep(r) / _mean_sep(base)
                       + _mean_err(r, "bearing_error_rad") / _mean_err(base, "bearing_error_rad"))
        vs = "—" if best is None else (f"{_ratio_text(_ratio(_mean_sep(best), _mean_sep(base)))}, "
                                       f"{_ratio_text(_ratio(_mean_err(best, 'bearing_error_rad'), _mean_err(base, 'bearing_error_rad')))}")
        tg = targets(tr, rows)
        met = sum(1 for _, ok, _ in tg if ok)
        judged = sum(1 for _, ok, _ in tg if ok is not None)
        over = (" with " + ", ".join(f"`{k}: {v}`" for k, v in tr.overrides.items())) if tr.overrides else ""
        t.append(f"| {tr.title} | `{tr.scenario}`{over} | "
                 f"{pair(paper)} | {pair(tuned) if tuned else 'not evaluated'} | "
                 f"{'—' if best is None else best['label'] + ': ' + pair(best)} | {vs} | {met}/{judged} |")
    return "\n".join(t)


if __name__ == "__main__":
    main()
