"""``rise-formation tune``: controller gains by Bayesian optimisation (Optuna TPE), locally or on Ray.

::

    rise-formation tune --controller nn_rise --variant stabilised --scenario paper_scenario1 \\
        --params k_s=10:200:log,beta2=1:60:log --trials 40 --seeds 0-1 --max-cycles 20000 \\
        --engine ray --out tune_out

A trial is one :func:`rise_formation_env.evaluate` call (the sweep's
:class:`~rise_formation_env.bench.sweep.Cell`: controller, variant, scenario, the
trial's gains as ``params``, batched over ``--seeds``).

Objective (minimised), from the Table II errors of the trial:

    J = mean over followers of the separation error (m)
      + mean over followers of the bearing error (rad)

(each follower's error is its steady-state average, the mean over the seeds;
metres and radians are added with unit weight, as the two rows of Table II
have the same order of magnitude). **Hard failures**: a trial in which any
seed diverged or any robot collided (or which raised) gets
``J = FAILURE_PENALTY + number of failed seeds`` -- a large finite value, not a
pruned/failed Optuna trial, so that TPE learns that the region is bad (a FAIL
state would be ignored by the sampler and the region proposed again); such
trials are marked ``failed`` in the table and are never "best".

Search space (``--params``): ``name=low:high[:log][:int]`` separated by commas;
the names are the controller's gains (the ``*_GAINS`` tables of
:mod:`rise_formation_env.controllers.policies`, e.g. ``k_s``, ``beta2``,
``K_beta``, ``alpha0`` for ``nn_rise``).

Parallelism: Optuna's ask/tell interface with the sweep engines
(:func:`rise_formation_env.bench.sweep.run_tasks`), chosen over Ray Tune with an
``OptunaSearch`` because (1) the same code runs on the local process pool and
on Ray, and no Ray is needed without ``--engine ray``; (2) the study lives in the
driver (no shared storage, no Tune trial folders or actor per trial); (3) the
trials are asked in rounds of ``--batch`` and told back in trial order, so the
sampler (TPE, seeded with ``--sampler-seed``) sees the same history whatever
finished first: the same command gives the same trials on either engine.

Outputs in ``--out``: ``best.json`` (best gains, J, its errors, the command),
``trials.csv`` (one row per trial) and ``tune.png`` (J per trial and best so
far; J against each tuned gain).

``rise-formation tune --report docs/tuning.md`` runs the fixed comparison of
:func:`tuning_report` (NN/RISE variants tuned, then NN [15] at the same gains,
on held-out seeds) and writes that document.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

from ..sim.config import ConfigError
from .formatting import fixed_text, mean_std_text
from .sweep import Cell, evaluate_cell, ray_session, require_extra, run_tasks

__all__ = ["ParamRange", "parse_space", "objective", "FAILURE_PENALTY", "TuneResult", "tune", "tuning_report",
           "tunable_params"]

#: value of J for a trial with a diverged seed, a collision or an error (plus the number of failed seeds).
FAILURE_PENALTY = 1000.0


@dataclass(frozen=True)
class ParamRange:
    """One tuned gain: ``low <= x <= high`` (log-uniform if ``log``; integers if ``integer``)."""

    name: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.low >= self.high:
            raise ConfigError(f"params: {self.name}: low < high (finite), got {self.low}:{self.high}")
        if self.log and self.low <= 0:
            raise ConfigError(f"params: {self.name}: a log range needs low > 0, got {self.low}")

    def suggest(self, trial: Any) -> float | int:
        if self.integer:
            return trial.suggest_int(self.name, int(self.low), int(self.high), log=self.log)
        return trial.suggest_float(self.name, self.low, self.high, log=self.log)


def tunable_params(controller: str) -> list[str]:
    """The numeric gains of ``controller`` (names of its gain tables)."""
    from .. import controllers as ctl

    classes = {c.name: c for c in (ctl.NNRISEPolicy, ctl.NNPolicy, ctl.ComputedTorquePolicy)}
    if controller not in classes:
        raise ConfigError(f"controller: one of {sorted(classes)}, got {controller!r}")
    out = []
    for table in classes[controller].gain_tables:
        out += [k for k, v in table.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
                and k != "seed"]
    return out


def parse_space(text: str | Mapping[str, Any], controller: str) -> dict[str, ParamRange]:
    """``"k_s=10:200:log,beta2=1:60"`` (or a mapping ``name -> "low:high[:log][:int]"``) -> ranges.

    Raises:
        ConfigError: malformed entry, a name that is not a gain of ``controller``
            (the allowed names are listed), or an empty range.
    """
    items = list(text.items()) if isinstance(text, Mapping) else [
        tuple(p.split("=", 1)) if "=" in p else (p, "") for p in str(text).replace(" ", "").split(",") if p]
    allowed = tunable_params(controller)
    out: dict[str, ParamRange] = {}
    for name, spec in items:
        if name not in allowed:
            raise ConfigError(f"params: {name!r} is not a numeric gain of {controller!r}; allowed: {sorted(allowed)}")
        parts = str(spec).split(":")
        flags = parts[2:]
        bad = [f for f in flags if f not in ("log", "int")]
        if len(parts) < 2 or bad:
            raise ConfigError(f"params: {name}: 'low:high[:log][:int]', got {spec!r}")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise ConfigError(f"params: {name}: low and high must be numbers, got {spec!r}") from None
        out[name] = ParamRange(name, lo, hi, log="log" in flags, integer="int" in flags)
    if not out:
        raise ConfigError("params: at least one 'name=low:high'")
    return out


def objective(line: Mapping[str, Any]) -> tuple[float, str]:
    """``(J, status)`` of a trial's results line (see the module docstring).

    ``status`` is ``"ok"`` or ``"failed: <why>"``.
    """
    if line.get("status") != "ok":
        err = line.get("error") or {}
        return FAILURE_PENALTY + len(line.get("cell", {}).get("seeds", [])), \
            f"failed: {err.get('type')}: {str(err.get('message'))[:80]}"
    n = len(line["seeds"])
    div = int(line["diverged"]["count"])
    coll_seeds = sum(1 for c in line["collisions"]["per_seed"] if c > 0)
    if div or coll_seeds:
        bad = len({r["seed"] for r in line["diverged"]["per_seed"] if r["diverged"]}
                  | {s for s, c in zip(line["seeds"], line["collisions"]["per_seed"]) if c > 0})
        why = ", ".join(x for x in (f"diverged {div}/{n}" if div else "",
                                    f"collisions in {coll_seeds}/{n} seeds" if coll_seeds else "") if x)
        return FAILURE_PENALTY + bad, f"failed: {why}"
    pf = line["per_follower"]
    sep = [v["separation_error_m"] for v in pf.values()]
    brg = [v["bearing_error_rad"] for v in pf.values()]
    if any(x is None for x in sep + brg):
        return FAILURE_PENALTY + n, "failed: errors undefined"
    return float(sum(sep) / len(sep) + sum(brg) / len(brg)), "ok"


def _agent_count(cfg: Any) -> int:
    """Robots acting in a trial: the scenario's ``controlled`` agents, or every robot (N followers + leader)."""
    if cfg.controlled is not None:
        return len(cfg.controlled)
    return (len(cfg.formation.followers) or int(cfg.formation.n_followers)) + 1


def torque_gains() -> set[str]:
    """The gains of the torque laws (NN (19), RISE (20)-(21), (30), computed torque): unused in velocity mode."""
    from ..controllers import policies as pol

    return {k for t in (pol.NN_GAINS, pol.RISE_GAINS, pol.CT_GAINS) for k in t}


def _check_space_acts(space: Mapping[str, ParamRange], cfg: Any, controller: str) -> None:
    """In velocity mode an analytic controller returns the kinematic command of (10) and the env's
    velocity loop tracks it: a torque-law gain changes nothing there, so tuning one is refused."""
    if getattr(cfg.action, "mode", "torque") != "velocity":
        return
    dead = sorted(set(space) & torque_gains())
    if dead:
        raise ConfigError(
            f"params: {dead} are torque-law gains of {controller!r}, unused in velocity mode (scenario "
            f"{cfg.name!r}: action.mode velocity, the analytic controllers return the kinematic command of "
            f"(10), tracked by the inner loop of action.inner_loop, whose gains are action.inner_params); tune the "
            f"kinematic gains instead, e.g. k1, k2, k3")


def _guarded_eval(cell: Cell) -> dict[str, Any]:
    from .sweep import guarded

    return guarded(evaluate_cell, cell)


@dataclass
class TuneResult:
    """Outcome of :func:`tune`.

    Attributes:
        best_params: the gains of the best non-failed trial (``{}`` if every trial failed).
        best_value: its J (``None`` if none).
        best_trial: its number.
        trials: one row per trial: ``number``, ``value``, ``status``, ``params``,
            ``separation_m``, ``bearing_rad`` (means over followers), ``wall_time_s``.
        paths: ``best``, ``trials``, ``plot`` output paths (when written).
        wall_time_s: wall time of the whole study (s).
        budget: the compute budget: ``trials``, ``seeds`` per trial, ``episode_samples`` (control samples
            of a trial's episode), ``agents`` (controlled robots), ``agent_steps`` (their product:
            the unit a learned model's training budget is stated in), ``cpus``.
    """

    controller: str
    variant: str
    scenario: str
    seeds: list[int]
    overrides: dict[str, Any]
    space: dict[str, ParamRange]
    best_params: dict[str, Any]
    best_value: float | None
    best_trial: int | None
    trials: list[dict[str, Any]]
    paths: dict[str, str] = field(default_factory=dict)
    wall_time_s: float | None = None
    budget: dict[str, Any] = field(default_factory=dict)


def _follower_means(line: Mapping[str, Any]) -> tuple[float | None, float | None]:
    if line.get("status") != "ok":
        return None, None
    pf = line["per_follower"]
    sep = [v["separation_error_m"] for v in pf.values()]
    brg = [v["bearing_error_rad"] for v in pf.values()]
    if any(x is None for x in sep + brg):
        return None, None
    return sum(sep) / len(sep), sum(brg) / len(brg)


def tune(controller: str, variant: str, scenario: str, space: str | Mapping[str, Any], trials: int, *,
         seeds: Any = "0-1", overrides: Mapping[str, Any] | None = None, params: Mapping[str, Any] | None = None,
         engine: str = "local", address: str | None = None, workers: int | None = None, batch: int | None = None,
         sampler_seed: int = 0, out_dir: str | os.PathLike | None = None, command: str = "",
         progress: Callable[[str], None] | None = None) -> TuneResult:
    """Tune the gains in ``space`` of ``controller [variant]`` on ``scenario`` with Optuna's TPE.

    Args:
        controller, variant, scenario: what is tuned, where.
        space: ``"k_s=10:200:log,..."`` or a mapping (:func:`parse_space`).
        trials: number of trials (>= 1).
        seeds: seeds of every trial (one batched evaluate call).
        overrides: env overrides of every trial (e.g. ``{"max_cycles": 20000}``).
        params: fixed controller parameters of every trial (not tuned).
        engine, address, workers: as for :func:`rise_formation_env.bench.sweep.run_tasks`.
        batch: trials asked per round (default ``workers`` or the CPU count);
            the trials depend on it, not on the engine.
        sampler_seed: seed of the TPE sampler.
        out_dir: write ``best.json``, ``trials.csv``, ``tune.png`` there (``None``: nothing written).
        command: the command line recorded in ``best.json``.

    Raises:
        ExtraMissingError: Optuna (extra ``tune``) or, with ``engine="ray"``, Ray (extra ``ray``) missing.
        ConfigError: bad space, seeds or overrides.
    """
    optuna = require_extra("optuna", "tune", "rise-formation tune")
    if engine == "ray":
        require_extra("ray", "ray", "rise-formation tune --engine ray")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ConfigError(f"trials: an integer >= 1, got {trials!r}")
    rng = parse_space(space, controller)
    fixed = dict(params or {})
    clash = sorted(set(fixed) & set(rng))
    if clash:
        raise ConfigError(f"params: {clash} are both fixed and tuned")
    probe = Cell(scenario, controller, variant, seeds, dict(overrides or {}), fixed)  # validates seeds/overrides
    from ..sim.config import load_scenario

    cfg = load_scenario(scenario, **dict(probe.overrides))
    _check_space_acts(rng, cfg, controller)
    from .. import controllers as ctl

    if variant not in ctl.available().get(controller, []):
        raise ConfigError(f"variant: one of {ctl.available().get(controller)} for {controller!r}, got {variant!r}")
    n_batch = int(batch or workers or os.cpu_count() or 1)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=int(sampler_seed), n_startup_trials=min(10, max(1, trials // 3)))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def rounds() -> None:
        while len(rows) < trials:
            asked = [study.ask() for _ in range(min(n_batch, trials - len(rows)))]
            cells = []
            for tr in asked:
                gains = {name: r.suggest(tr) for name, r in rng.items()}
                cells.append(Cell(scenario, controller, variant, probe.seeds, probe.overrides, {**fixed, **gains}))
            lines: dict[int, Any] = dict(run_tasks(_guarded_eval, cells, engine=engine, address=address,
                                                   workers=workers))
            for k, tr in enumerate(asked):  # told in trial order: the history does not depend on timing
                line = lines[k]
                if not isinstance(line, Mapping):  # the worker died on every attempt
                    line = {"status": "error", "cell": cells[k].keys(),
                            "error": {"type": type(line).__name__, "message": str(line)}}
                value, status = objective(line)
                tr.set_user_attr("status", status)
                study.tell(tr, value)
                sep, brg = _follower_means(line)
                rows.append({"number": tr.number, "value": value, "status": status,
                             "params": {n: tr.params[n] for n in rng},
                             "separation_m": sep, "bearing_rad": brg,
                             "wall_time_s": line.get("wall_time_s")})
                if progress is not None:
                    best = min((r["value"] for r in rows if r["status"] == "ok"), default=None)
                    progress(f"trial {tr.number:3d}  J = {value:10.5f}  {status:<40s} "
                             + " ".join(f"{n}={v:.4g}" for n, v in tr.params.items())
                             + (f"   best {best:.5f}" if best is not None else "")
                             + f"   ({time.perf_counter() - t0:.0f} s)")

    if engine == "ray":
        with ray_session(address, workers):
            rounds()
    else:
        rounds()
    good = [r for r in rows if r["status"] == "ok"]
    best = min(good, key=lambda r: (r["value"], r["number"])) if good else None
    res = TuneResult(controller, variant, scenario, list(probe.seeds), dict(probe.overrides), rng,
                     dict(best["params"]) if best else {}, best["value"] if best else None,
                     best["number"] if best else None, rows)
    res.wall_time_s = time.perf_counter() - t0
    agents = _agent_count(cfg)
    res.budget = {"trials": len(rows), "seeds": len(probe.seeds), "episode_samples": int(cfg.sim.max_cycles),
                  "agents": agents, "agent_steps": None if agents is None else
                  len(rows) * len(probe.seeds) * int(cfg.sim.max_cycles) * agents, "cpus": os.cpu_count()}
    if out_dir is not None:
        res.paths = write_outputs(res, out_dir, fixed, command, engine, sampler_seed, n_batch)
    return res


def write_outputs(res: TuneResult, out_dir: str | os.PathLike, fixed: Mapping[str, Any] | None = None,
                  command: str = "", engine: str = "local", sampler_seed: int = 0, batch: int = 1) -> dict[str, str]:
    """``best.json``, ``trials.csv`` and ``tune.png`` of a :class:`TuneResult` in ``out_dir``."""
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    best_row = next((r for r in res.trials if r["number"] == res.best_trial), None)
    best = {
        "controller": res.controller, "variant": res.variant, "scenario": res.scenario, "seeds": res.seeds,
        "overrides": res.overrides, "fixed_params": dict(fixed or {}),
        "space": {n: {"low": r.low, "high": r.high, "log": r.log, "int": r.integer} for n, r in res.space.items()},
        "objective": "mean_f separation_error_m + mean_f bearing_error_rad; diverged/collided trials = "
                     f"{FAILURE_PENALTY:g} + failed seeds",
        "best_params": res.best_params, "best_value": res.best_value, "best_trial": res.best_trial,
        "best_separation_m": best_row["separation_m"] if best_row else None,
        "best_bearing_rad": best_row["bearing_rad"] if best_row else None,
        "trials": len(res.trials), "failed_trials": sum(1 for r in res.trials if r["status"] != "ok"),
        "sampler": {"name": "TPESampler", "seed": sampler_seed, "batch": batch}, "engine": engine,
        "command": command, "wall_time_s": res.wall_time_s, "budget": res.budget,
    }
    paths = {"best": os.path.join(out_dir, "best.json"), "trials": os.path.join(out_dir, "trials.csv"),
             "plot": os.path.join(out_dir, "tune.png")}
    with open(paths["best"], "w", encoding="utf-8") as fh:
        json.dump(best, fh, indent=2, allow_nan=False)
        fh.write("\n")
    names = list(res.space)
    with open(paths["trials"], "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "value", "status", *names, "separation_m", "bearing_rad", "wall_time_s"])
        for r in res.trials:
            w.writerow([r["number"], repr(r["value"]), r["status"], *[repr(r["params"][n]) for n in names],
                        "" if r["separation_m"] is None else repr(r["separation_m"]),
                        "" if r["bearing_rad"] is None else repr(r["bearing_rad"]),
                        "" if r["wall_time_s"] is None else f"{r['wall_time_s']:.3f}"])
    plot_trials(res, paths["plot"])
    return paths


def plot_trials(res: TuneResult, path: str) -> str:
    """J per trial (failed trials at the top, marked x) with the best so far, and J against each tuned gain."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    names = list(res.space)
    fig, axes = plt.subplots(1, 1 + len(names), figsize=(4.2 * (1 + len(names)), 3.6), squeeze=False)
    ax = axes[0, 0]
    ok = [r for r in res.trials if r["status"] == "ok"]
    bad = [r for r in res.trials if r["status"] != "ok"]
    top = max([r["value"] for r in ok], default=1.0) * 1.15
    ax.plot([r["number"] for r in ok], [r["value"] for r in ok], "o", ms=4, label="trial")
    if bad:
        ax.plot([r["number"] for r in bad], [top] * len(bad), "x", color="tab:red", label="diverged / collided")
    best, xs, ys = math.inf, [], []
    for r in sorted(res.trials, key=lambda r: r["number"]):
        if r["status"] == "ok" and r["value"] < best:
            best = r["value"]
        if math.isfinite(best):
            xs.append(r["number"])
            ys.append(best)
    ax.step(xs, ys, where="post", color="k", lw=1.2, label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("J = mean sep. (m) + mean bearing (rad)")
    ax.set_title(f"{res.controller} [{res.variant}] on {os.path.basename(res.scenario)}", fontsize=9)
    ax.legend(fontsize=7)
    for k, n in enumerate(names, 1):
        a = axes[0, k]
        a.plot([r["params"][n] for r in ok], [r["value"] for r in ok], "o", ms=4)
        if bad:
            a.plot([r["params"][n] for r in bad], [top] * len(bad), "x", color="tab:red")
        if res.space[n].log:
            a.set_xscale("log")
        a.set_xlabel(n)
        if res.best_params:
            a.axvline(res.best_params[n], color="k", lw=0.8, ls="--")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------
# docs/tuning.md
# ---------------------------------------------------------------------------

#: the comparison of docs/tuning.md (budget for ~5-10 min on 2 cores).
REPORT_SCENARIO = "paper_scenario1"
REPORT_VARIANTS = ("paper", "constant_alpha", "stabilised")
REPORT_SPACE = "k_s=10:500:log,beta2=1:60:log,K_beta=1:60:log,alpha0=1:30:log"
REPORT_TRIALS = 30
REPORT_TUNE_SEEDS = "0-1"
REPORT_TUNE_CYCLES = 20000   # 20 s of the 40 s episode
REPORT_EVAL_SEEDS = "100-104"  # held out: never seen while tuning
REPORT_COMMAND = "rise-formation tune --report docs/tuning.md"


def _cell_text(c: Mapping[str, Any]) -> str:
    if c["below"] is None:
        return "undefined"
    return ("**below**" + (" (significant)" if c["significant"] else "")) if c["below"] else "not below"


def claim2_section(pairs: Sequence[tuple[str, Mapping[str, Any] | None, Mapping[str, Any] | None]]) -> list[str]:
    """Markdown lines of Claim 2 per follower: for each ``(label, nn_rise_line, nn_line)`` (evaluation
    results as dicts, ``None`` when there is no such run), a summary row (cells below out of ten, the
    verdict, where it fails) and a table with both errors of every follower, NN/RISE against NN [15],
    their ratio and whether NN/RISE is below (:func:`rise_formation_env.bench.comparison.per_follower_below`).
    Ends with the sentence naming the variants for which the claim holds on every cell, or the closest."""
    from .comparison import ERRORS, claim_holds, per_follower_below

    summary = ["| NN/RISE variant (tuned) vs NN [15] at equal gains | cells below | verdict | not below | "
               "significant for |", "|---|---|---|---|---|"]
    detail: list[str] = []
    scored: list[tuple[int, int, str]] = []
    for label, a, b in pairs:
        if a is None or b is None or a.get("status", "ok") != "ok" or b.get("status", "ok") != "ok":
            summary.append(f"| {label} | — | undefined | no tuned gains or a failed run | — |")
            continue
        cells = per_follower_below(a, b)
        verdict, fails, sig, held, total = claim_holds(cells)
        scored.append((held, total, label))
        missing = [f"{f} {name}" for f, c in cells.items() for name, x in c.items() if not x["below"]]
        summary.append(f"| {label} | {held}/{total} | **{verdict}** | {', '.join(missing) or '—'} | "
                       f"{', '.join(sig) or '—'} |")
        detail += ["", f"**{label}** against NN [15] at equal gains, means ± std over seeds "
                   f"(NN/RISE / NN [15] = ratio):", "",
                   "| follower | " + " | ".join(f"{n} NN/RISE ({u}) | {n} NN [15] ({u}) | ratio | {n}"
                                                 for _, n, u in ERRORS) + " |",
                   "|---|" + "---|---|---|---|" * len(ERRORS)]
        for f, c in cells.items():
            parts = []
            for key, n, _ in ERRORS:
                x = c[n]
                parts.append(f"{mean_std_text(x['a'], a['per_follower'][f].get(key + '_std'), 5)} | "
                             f"{mean_std_text(x['b'], b['per_follower'][f].get(key + '_std'), 5)} | "
                             f"{fixed_text(x['ratio'], 3)} | {_cell_text(x)}")
            detail.append(f"| {f} | " + " | ".join(parts) + " |")
    all_ten = [lab for held, total, lab in scored if held == total]
    if all_ten:
        close = f"The claim holds on every follower, separation and bearing, for: {', '.join(all_ten)}."
    elif scored:
        held, total, lab = max(scored, key=lambda t: t[0] / t[1])
        close = (f"The claim holds on every follower for none of the tuned variants; the closest is {lab} "
                 f"({held}/{total} cells), the cells not below are in its table.")
    else:
        close = "No tuned variant completed its run, so the claim is undefined for every one."
    return summary + detail + ["", close]


def tuning_report(path: str, *, trials: int = REPORT_TRIALS, engine: str = "local", address: str | None = None,
                  workers: int | None = None, out_dir: str = "tune_out/report",
                  progress: Callable[[str], None] | None = None) -> str:
    """Tune every NN/RISE variant of :data:`REPORT_VARIANTS`, then evaluate on held-out seeds at full
    horizon: NN/RISE at its default and its tuned gains, and NN [15] (variant ``paper``) at its default
    gains and at the tuned NN/RISE gains it shares (``k_s``); write the markdown to ``path``.

    Returns the path written. The per-variant study outputs go to ``out_dir/<variant>/``.
    """
    import platform

    import numpy as np

    from .._version import __version__
    from ..learning.model_folders import source_commit
    from .sweep import run_cells

    t0 = time.perf_counter()
    studies: dict[str, TuneResult] = {}
    for var in REPORT_VARIANTS:
        if progress:
            progress(f"tuning nn_rise [{var}]: {trials} trials")
        studies[var] = tune("nn_rise", var, REPORT_SCENARIO, REPORT_SPACE, trials, seeds=REPORT_TUNE_SEEDS,
                            overrides={"max_cycles": REPORT_TUNE_CYCLES}, engine=engine, address=address,
                            workers=workers, batch=2, out_dir=os.path.join(out_dir, var),
                            command=f"{REPORT_COMMAND} (variant {var})", progress=progress)
    nn_shared = set(tunable_params("nn"))
    cells: dict[str, Cell] = {}
    cells["nn/paper default"] = Cell(REPORT_SCENARIO, "nn", "paper", REPORT_EVAL_SEEDS)
    for var, st in studies.items():
        cells[f"nn_rise/{var} default"] = Cell(REPORT_SCENARIO, "nn_rise", var, REPORT_EVAL_SEEDS)
        if st.best_params:
            cells[f"nn_rise/{var} tuned"] = Cell(REPORT_SCENARIO, "nn_rise", var, REPORT_EVAL_SEEDS, {},
                                                 st.best_params)
            shared = {k: v for k, v in st.best_params.items() if k in nn_shared}
            if shared:
                cells[f"nn/paper at {var} gains"] = Cell(REPORT_SCENARIO, "nn", "paper", REPORT_EVAL_SEEDS, {},
                                                         shared)
    uniq: dict[str, Cell] = {}
    for k, c in cells.items():
        uniq.setdefault(c.id, c)
    if progress:
        progress(f"evaluating {len(uniq)} cells on seeds {REPORT_EVAL_SEEDS} (full horizon)")
    recs = {r.cell.id: r for r in run_cells(list(uniq.values()), engine=engine, address=address, workers=workers)}
    wall = time.perf_counter() - t0

    def row(label: str, key: str) -> str:
        c = cells.get(key)
        if c is None:
            return f"| {label} | — | — | — | — | no tuned gains (every trial failed) |"
        line = recs[c.id].line
        value, status = objective(line)
        sep, brg = _follower_means(line)
        gains = ", ".join(f"{k} = {v:.4g}" for k, v in c.params.items()) or "defaults"
        return (f"| {label} | {gains} | {fixed_text(sep, 5)} | {fixed_text(brg, 5)} | "
                f"{fixed_text(value, 5) if status == 'ok' else '—'} | "
                f"{status if status != 'ok' else 'ran to the end'} |")

    L = [
        "# Gain tuning: NN/RISE variants vs NN [15] at equal gains",
        "",
        f"<!-- generated by `{REPORT_COMMAND}` (rise_formation_env/bench/tune.py:tuning_report); do not edit by hand -->",
        "",
        f"Generated by `{REPORT_COMMAND}` in {wall:.0f} s on {os.cpu_count()} CPU(s) (engine `{engine}`), "
        f"rise-formation-env {__version__}, commit `{source_commit()}`, Python {platform.python_version()}, "
        f"numpy {np.__version__}. Nothing below is typed in.",
        "",
        "## Method",
        "",
        f"* Tuned: `nn_rise` variants {', '.join(f'`{v}`' for v in REPORT_VARIANTS)} on `{REPORT_SCENARIO}` "
        f"(Section IV, noise and disturbances on), gains `{REPORT_SPACE}` (`low:high`, log-uniform), "
        f"{trials} trials each, Optuna TPE (seed 0, rounds of 2 trials), each trial one `evaluate` over seeds "
        f"{REPORT_TUNE_SEEDS} cut to {REPORT_TUNE_CYCLES} control samples ({REPORT_TUNE_CYCLES / 1000:g} s).",
        "* Budget of one study: trials × seeds × control samples × robots; the wall time of each study is "
        "in the studies table.",
        "* Objective J = mean over F1..F5 of the steady-state separation error (m) + mean over F1..F5 of the "
        f"bearing error (rad) (Table II's two rows, unit weights). A trial with a diverged seed or a collision "
        f"is a hard failure: J = {FAILURE_PENALTY:g} + failed seeds (never best).",
        f"* Checked on held-out seeds {REPORT_EVAL_SEEDS} at the full 40 s horizon (steady state = last half): "
        "NN/RISE at its default and at its tuned gains, and NN [15] (`nn`, variant `paper`) at its default "
        "gains and at the tuned gains it shares with NN/RISE (`k_s`; β2, K_β, α0 are RISE-only), i.e. "
        "NN [15] at equal gains.",
        "",
        "## Results (held-out seeds, full horizon)",
        "",
        "| controller | gains | separation (m), mean over followers | bearing (rad), mean over followers | J "
        "| outcome |",
        "|---|---|---|---|---|---|",
        row("NN [15] [paper], default gains", "nn/paper default"),
    ]
    for var in REPORT_VARIANTS:
        L.append(row(f"NN/RISE [{var}], default gains", f"nn_rise/{var} default"))
        L.append(row(f"NN/RISE [{var}], tuned", f"nn_rise/{var} tuned"))
        L.append(row(f"NN [15] [paper] at the NN/RISE [{var}] gains", f"nn/paper at {var} gains"))
    L += ["", "## Claim 2 per follower: tuned NN/RISE below NN [15] at equal gains",
          "", "The paper's Table II claims NN/RISE below NN [15] for every follower on both errors (ten cells for "
          f"five followers). Here: each tuned variant against NN [15] at the gains it shares, Scenario I with "
          f"noise and disturbances, 1 ms control, held-out seeds {REPORT_EVAL_SEEDS}. A cell is **below** when "
          "the NN/RISE mean over the seeds is strictly below NN [15]'s, *significant* when the difference "
          "exceeds two standard errors over the seeds (the reproduction report's criterion).", ""]
    L += claim2_section([(f"[{var}]", recs[cells[f"nn_rise/{var} tuned"].id].line
                          if f"nn_rise/{var} tuned" in cells else None,
                          recs[cells[f"nn/paper at {var} gains"].id].line
                          if f"nn/paper at {var} gains" in cells else None) for var in REPORT_VARIANTS])
    L += ["", "## Studies (tuning seeds, shortened horizon)", "",
          "| variant | trials | failed (diverged/collided) | best J | best trial | best gains | budget | wall time |",
          "|---|---|---|---|---|---|---|---|"]
    for var, st in studies.items():
        nfail = sum(1 for r in st.trials if r["status"] != "ok")
        gains = ", ".join(f"{k} = {v:.4g}" for k, v in st.best_params.items()) or "—"
        bd = st.budget
        L.append(f"| `{var}` | {len(st.trials)} | {nfail} | {fixed_text(st.best_value, 5)} | "
                 f"{st.best_trial if st.best_trial is not None else '—'} | {gains} | {bd['trials']} × "
                 f"{bd['seeds']} × {bd['episode_samples']} × {bd['agents']} = {bd['agent_steps']:,} robot-steps | "
                 f"{st.wall_time_s:.0f} s |")
    L += ["", "Per study: `best.json`, `trials.csv` and `tune.png` in "
          f"`{out_dir}/<variant>/` of the run (not committed). One study alone:", "",
          "```",
          f"rise-formation tune --controller nn_rise --variant stabilised --scenario {REPORT_SCENARIO} \\",
          f"    --params {REPORT_SPACE} --trials {trials} --seeds {REPORT_TUNE_SEEDS} "
          f"--max-cycles {REPORT_TUNE_CYCLES} --out tune_out",
          "```", ""]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(L))
    return path

