"""The generalisation table: every shipped model and the analytic rows on the held-out test set.

The held-out test set is the scenario files of ``configs/heldout/`` (shipped; loaded by name,
``rise_formation_env.parallel_env("heldout/sinusoid")``): variants of ``rl_followers`` that no
training used, each in velocity mode with normalised actions (``action.normalize: true``), so that
every shipped velocity-mode model accepts it (``learning.model_folders.check_compatible``): other
reference shapes, speeds outside the training range, the plant 25 % heavier or lighter, stronger
noise, static obstacles, another wedge geometry and larger formations (``heldout/column_8``,
``heldout/large_wedge_24``: a five-follower shared policy on seven and 23 followers).

Every (row, variant) cell is one :func:`rise_formation_env.evaluate` call on the seeds (batched
env; the analytic rows' fused rollouts), run as tasks on a process pool
(:func:`rise_formation_env.bench.sweep.run_tasks`, one numba and one torch thread per worker).
:func:`measure` returns the cells, :func:`targets` the targets computed from them, :func:`section`
the markdown; :func:`generalisation_section` does all three and is what ``baselines/leaderboard.py``
appends to ``docs/leaderboard.md`` (same command). To look at the section alone::

    python baselines/generalisation.py --out /tmp/generalisation.md
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HERE = os.path.dirname(os.path.abspath(__file__))
MODELS = os.path.join(HERE, "models")

#: the folder of ``configs/`` (and scenario-name prefix) of the held-out test set.
HELDOUT = "heldout"
#: (label, controller, variant) of the analytic rows (the leaderboard's).
ANALYTIC = (
    ("nn_rise/stabilised", "nn_rise", "stabilised"),
    ("nn_rise/stabilised_high_gain", "nn_rise", "stabilised_high_gain"),
    # the trailing slot: string-stable in deep formation trees (column_8, large_wedge_24)
    ("nn_rise/stabilised_chain", "nn_rise", "stabilised_chain"),
    ("nn/stabilised_high_gain", "nn", "stabilised_high_gain"),
    ("computed_torque/stabilised", "computed_torque", "stabilised"),
)
#: the row the separation errors are compared with.
REFERENCE = "nn_rise/stabilised_high_gain"
#: model kinds trained from scratch (not a correction of a reference law, not cloned from one).
FROM_SCRATCH_KINDS = ("sb3", "benchmarl", "rllib")
#: target: the best from-scratch model completes at least this fraction of the table's episodes.
SCRATCH_COMPLETION = 0.9
#: target: a learned model is below the reference's separation error on at least this fraction of the variants.
BELOW_REFERENCE_FRACTION = 0.5
#: the variants of other formation sizes a five-follower model must complete.
FORMATION_SIZE_VARIANTS = (f"{HELDOUT}/column_8", f"{HELDOUT}/large_wedge_24")


def heldout_scenarios() -> list[str]:
    """Names of the held-out scenarios (``heldout/<name>``), sorted."""
    from rise_formation_env import available_scenarios

    return [n for n in available_scenarios() if n.startswith(HELDOUT + "/")]


def model_folders() -> list[str]:
    """The shipped velocity-mode model folders (``baselines/models/*`` with a ``meta.json``): the
    held-out variants are velocity-mode scenarios, so the torque track's models have no cell here."""
    if not os.path.isdir(MODELS):
        return []
    out = []
    for d in sorted(os.listdir(MODELS)):
        meta = os.path.join(MODELS, d, "meta.json")
        if os.path.isfile(meta):
            with open(meta, encoding="utf-8") as fh:
                if json.load(fh).get("action_mode", "velocity") == "velocity":
                    out.append(os.path.join(MODELS, d))
    return out


@dataclass(frozen=True)
class Task:
    """One cell: ``label``'s policy (an analytic ``controller``/``variant`` or the model in ``folder``) on
    ``scenario`` for ``seeds``."""

    label: str
    scenario: str
    seeds: tuple[int, ...]
    controller: str | None = None
    variant: str | None = None
    folder: str | None = None
    max_cycles: int | None = None


def _one_torch_thread() -> None:
    """One torch thread per worker (the pool runs one task per core; torch's default of one thread per
    core makes a small network's forward pass many times slower on a loaded machine)."""
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(1)


def _mean(values: Sequence[float | None]) -> float | None:
    return None if not values or any(v is None for v in values) else float(sum(values) / len(values))


def cell_summary(d: Mapping[str, Any]) -> dict[str, Any]:
    """The cell of one evaluation (the JSON of ``EvaluationResult``): seeds, completed, diverged,
    collisions, the mean over followers of the steady-state separation and bearing errors (``None``
    when no seed completed), and how each early-ended episode ended (``{seed, ended, time_s, cause,
    robots}``: the robots that collided)."""
    pf = d["per_follower"]
    early = []
    for s, ps, dv in zip(d["seeds"], d["per_seed"], d["diverged"]["per_seed"]):
        if ps["completed"]:
            continue
        t = dv["time_s"] if dv["diverged"] and dv["time_s"] is not None else ps["sim_time_s"]
        early.append({"seed": s, "ended": ps["ended"], "time_s": t, "cause": dv["cause"] if dv["diverged"] else "",
                      "robots": sorted((r for r, k in ps["collisions"].items() if k), key=_robot_order)})
    return {
        "seeds": len(d["seeds"]),
        "completed": len(d["completed_seeds"]),
        "diverged": int(d["diverged"]["count"]),
        "collisions": int(d["collisions"]["total"]),
        "separation_m": _mean([pf[f]["separation_error_m"] for f in pf]),
        "bearing_rad": _mean([pf[f]["bearing_error_rad"] for f in pf]),
        "followers": len(pf),
        "early": early,
        "wall_time_s": float(d["wall_time_s"]),
    }


def _robot_order(name: str) -> tuple[int, int]:
    return (0, 0) if not name[1:].isdigit() else (1, int(name[1:]))


def evaluate_task(task: Task) -> dict[str, Any]:
    """Run one cell (in a worker): :func:`cell_summary` of its evaluation; a model the env refuses
    (``ModelMismatchError``) gives ``{"refused": message}``, a missing library ``{"not_evaluated": why}``."""
    import rise_formation_env as rfe
    from rise_formation_env.learning.model_folders import ModelMismatchError, load_policy

    kw = {} if task.max_cycles is None else {"max_cycles": task.max_cycles}
    if task.folder is None:
        res = rfe.evaluate(task.controller, task.scenario, seeds=list(task.seeds), variant=task.variant,
                           keep_histories=False, **kw)
    else:
        _one_torch_thread()
        try:
            res = rfe.evaluate(load_policy(task.folder), task.scenario, seeds=list(task.seeds), keep_histories=False,
                               **kw)
        except ModelMismatchError as exc:
            return {"refused": str(exc)}
        except ImportError as exc:
            return {"not_evaluated": f"not evaluated ({exc})"}
    return cell_summary(json.loads(res.to_json()))


def rows_for(folders: Sequence[str]) -> list[dict[str, Any]]:
    """The table's rows: the analytic ones, then one per velocity-mode model folder (``label``, ``kind``, ``folder``,
    ``agents``; ``not_evaluated`` when the extra its folder needs is missing here)."""
    from baselines.replicates import train_seed_of
    from rise_formation_env.learning.model_folders import missing_extra, read_meta

    rows = [dict(label=label, kind="analytic", controller=name, variant=variant, folder=None, agents=None)
            for label, name, variant in ANALYTIC]
    for folder in folders:
        meta = read_meta(folder)
        if meta.action_mode != "velocity":  # the torque track's models: no cell on a velocity-mode variant
            continue
        row = dict(label=meta.name, kind=meta.kind, algorithm=meta.algorithm, folder=folder, controller=None,
                   variant=None, agents=len(meta.agents), scenario=meta.scenario,
                   replicate_of=meta.replicate_of, train_seed=train_seed_of(meta))
        miss = missing_extra(meta)
        if miss:
            row["not_evaluated"] = (f"not evaluated (needs the '{miss[0]}' extra: "
                                    f"pip install \"rise-formation-env[{miss[0]}]\")")
        rows.append(row)
    return rows


def measure(folders: Sequence[str] | None = None, seeds: str = "100-104", max_cycles: int | None = None,
            workers: int | None = None, variants: Sequence[str] | None = None,
            progress: Callable[[str], None] = print) -> dict[str, Any]:
    """Every row on every held-out variant: ``{"rows", "variants", "descriptions", "seeds", "n_seeds", "cells":
    {label: {variant: cell}}, "wall_time_s", "workers", "tasks"}`` (cells of :func:`evaluate_task`)."""
    import rise_formation_env as rfe
    from rise_formation_env.bench.evaluation import parse_seeds
    from rise_formation_env.bench.sweep import run_tasks

    folders = model_folders() if folders is None else list(folders)
    variants = heldout_scenarios() if variants is None else list(variants)
    rows = rows_for(folders)
    seed_list = tuple(parse_seeds(seeds))
    tasks = [Task(r["label"], v, seed_list, r["controller"], r["variant"], r["folder"], max_cycles)
             for v in variants for r in rows if not r.get("not_evaluated")]
    # the larger formations first (the longest tasks), so that the pool ends evenly
    size = {v: len(rfe.load_scenario(v).controlled or ()) for v in variants}
    tasks.sort(key=lambda t: -size[t.scenario])
    workers = max(1, min(os.cpu_count() or 1, len(tasks))) if workers is None else workers
    progress(f"generalisation: {len(rows)} rows x {len(variants)} held-out variants, seeds {seeds}: "
             f"{len(tasks)} evaluations on {workers} worker(s)")
    cells: dict[str, dict[str, Any]] = {r["label"]: {} for r in rows}
    t0, cpu0 = time.perf_counter(), _cpu_s()
    for done, (i, value) in enumerate(run_tasks(evaluate_task, tasks, workers=workers), 1):
        if isinstance(value, BaseException):
            value = {"not_evaluated": f"not evaluated ({type(value).__name__}: {value})"}
        cells[tasks[i].label][tasks[i].scenario] = value
        progress(f"  [{done}/{len(tasks)}] {tasks[i].label} on {tasks[i].scenario}: "
                 + (f"{value['completed']}/{value['seeds']} completed" if "completed" in value else
                    next(iter(value.values()))[:100]))
    rows, cells = merge_replicates(rows, cells, variants)
    return {"rows": rows, "variants": variants, "seeds": seeds, "n_seeds": len(seed_list),
            "descriptions": {v: rfe.load_scenario(v).description for v in variants},
            "followers": size, "cells": cells, "wall_time_s": time.perf_counter() - t0, "cpu_time_s": _cpu_s() - cpu0,
            "workers": workers, "tasks": len(tasks)}


def merge_cells(cells: Sequence[Mapping[str, Any]], train_seeds: Sequence[int | None]) -> dict[str, Any]:
    """One cell from the cells of a model's training runs on one variant (:func:`cell_summary` each, the
    shipped run first): episodes, completions, divergences and collisions summed over the runs, the
    errors the mean over training runs (``None`` when a run has none), the early-ended episodes with
    their seed as ``"t<k>/<seed>"``. A refused or not-evaluated run's cell is the result."""
    bad = next((c for c in cells if "completed" not in c), None)
    if bad is not None:
        return dict(bad)
    out = dict(cells[0])
    for k in ("seeds", "completed", "diverged", "collisions"):
        out[k] = sum(int(c[k]) for c in cells)
    for k in ("separation_m", "bearing_rad"):
        out[k] = _mean([c[k] for c in cells])
    out["early"] = [dict(e, seed=f"t{'?' if t is None else t}/{e['seed']}") for c, t in zip(cells, train_seeds)
                    for e in c["early"]]
    out["wall_time_s"] = sum(float(c["wall_time_s"]) for c in cells)
    out["train_runs"] = len(cells)
    return out


def merge_replicates(rows: Sequence[dict[str, Any]], cells: Mapping[str, Mapping[str, Any]],
                     variants: Sequence[str]) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """One row per model: the rows of a model's replicate training runs (``replicate_of``, see
    :mod:`baselines.replicates`) folded into its shipped run's row, whose cells become
    :func:`merge_cells` of the runs' (the mean over training seeds); the row gets ``runs`` (the run
    labels, shipped first). Rows without replicates are unchanged (``runs`` of one)."""
    members: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if r.get("replicate_of"):
            members.setdefault(r["replicate_of"], []).append(r)
    labels = {r["label"] for r in rows}
    orphans = sorted(set(members) - labels)
    if orphans:
        raise SystemExit(f"generalisation: replicates of {orphans}, which are not among the model folders")
    out_rows, out_cells = [], {}
    for r in rows:
        if r.get("replicate_of"):
            continue
        runs = [r] + sorted(members.get(r["label"], []), key=lambda x: (x["train_seed"] is None, x["train_seed"] or 0))
        row = dict(r, runs=[x["label"] for x in runs])
        bad = next((x for x in runs if x.get("not_evaluated")), None)
        if bad is not None:
            row["not_evaluated"] = bad["not_evaluated"]
        out_rows.append(row)
        if len(runs) == 1:
            out_cells[r["label"]] = dict(cells.get(r["label"], {}))
            continue
        out_cells[r["label"]] = {v: merge_cells([cells[x["label"]][v] for x in runs], [x["train_seed"] for x in runs])
                                 for v in variants if all(v in cells.get(x["label"], {}) for x in runs)}
    return out_rows, out_cells


def _row_name(r: Mapping[str, Any]) -> str:
    """A row's name in the tables: ``"x (mean over 3 training seeds)"`` for a model with replicates."""
    n = len(r.get("runs") or ())
    return r["label"] + (f" (mean over {n} training seeds)" if n > 1 else "")


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process and of its ended child processes (the pool's workers)."""
    import resource

    return sum(getattr(resource.getrusage(who), f) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
               for f in ("ru_utime", "ru_stime"))


def _evaluated(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    return [r for r in results["rows"] if not r.get("not_evaluated")]


def _cell(results: Mapping[str, Any], label: str, variant: str) -> dict[str, Any] | None:
    c = results["cells"].get(label, {}).get(variant)
    return c if c is not None and "completed" in c else None


def below_reference(results: Mapping[str, Any], label: str) -> list[str]:
    """The variants on which row ``label`` completes every seed with a mean separation error below the
    reference's (a variant where the reference completes no episode, so has no error, counts when the
    row completes every seed)."""
    out = []
    for v in results["variants"]:
        c, ref = _cell(results, label, v), _cell(results, REFERENCE, v)
        if c is None or c["completed"] != c["seeds"] or c["separation_m"] is None:
            continue
        if ref is None or ref["separation_m"] is None or c["separation_m"] < ref["separation_m"]:
            out.append(v)
    return out


def _short(variant: str) -> str:
    return variant.split("/", 1)[-1]


def _ended_text(c: Mapping[str, Any]) -> str:
    """``"2 collision (first at 0.9 s: F12, F18); 1 diverged (|omega| > 50 rad/s, first at 3.1 s)"``."""
    parts = []
    for how in ("collision", "diverged", "policy"):
        ep = [e for e in c["early"] if e["ended"] == how]
        if not ep:
            continue
        first = min(ep, key=lambda e: (e["time_s"] is None, e["time_s"] or 0.0))
        at = "" if first["time_s"] is None else f"first at {first['time_s']:.1f} s"
        what = ", ".join(first["robots"]) if how == "collision" else first["cause"]
        parts.append(f"{len(ep)} {how} ({at}{': ' if at and what else ''}{what})")
    return "; ".join(parts)


def targets(results: Mapping[str, Any]) -> list[tuple[str, bool | None, str]]:
    """``(target, met, evidence)`` computed from the cells (``met`` ``None``: nothing to judge)."""
    variants = results["variants"]
    learned = [r for r in _evaluated(results) if r["kind"] != "analytic"]
    skipped = [r for r in results["rows"] if r.get("not_evaluated")]
    note = ("" if not skipped else " (not evaluated here: " + ", ".join(f"`{r['label']}`" for r in skipped) + ")")
    out = []

    runs = {r["label"]: len(r.get("runs") or ()) or 1 for r in results["rows"]}

    def completion(label: str) -> tuple[int, int]:
        done = total = 0
        for v in variants:
            c = results["cells"].get(label, {}).get(v)
            ok = c is not None and "completed" in c
            total += c["seeds"] if ok else results["n_seeds"] * runs[label]  # a refused cell: not completed
            done += c["completed"] if ok else 0
        return done, total

    scratch = [r for r in learned if r["kind"] in FROM_SCRATCH_KINDS]
    what = (f"the best from-scratch model completes >= {SCRATCH_COMPLETION:.0%} of the table's episodes "
            f"(all {len(variants)} variants, all seeds)")
    if not scratch:
        out.append((what, None, "no from-scratch model evaluated" + note))
    else:
        counts = {r["label"]: completion(r["label"]) for r in scratch}
        best = max(counts, key=lambda k: (counts[k][0] / max(counts[k][1], 1), k))
        d, n = counts[best]
        ok = n > 0 and d / n >= SCRATCH_COMPLETION
        ev = f"best `{best}`: {d}/{n} = {d / max(n, 1):.0%}; " + ", ".join(
            f"`{k}` {v[0]}/{v[1]}" for k, v in sorted(counts.items()) if k != best) + note
        out.append((what, ok, ev))

    what = (f"at least one learned model is below the reference's mean separation error on at least "
            f"{BELOW_REFERENCE_FRACTION:.0%} of the variants (on a variant: every seed completed, and the "
            "reference's error larger or undefined because it completed no seed)")
    if not learned:
        out.append((what, None, "no learned model evaluated" + note))
    else:
        below = {r["label"]: below_reference(results, r["label"]) for r in learned}
        need = BELOW_REFERENCE_FRACTION * len(variants)
        best = max(below, key=lambda k: (len(below[k]), k))
        ok = len(below[best]) >= need
        which = ", ".join(_short(v) for v in below[best]) or "none"
        ev = f"best `{best}`: {len(below[best])}/{len(variants)} ({which}); " \
            + ", ".join(f"`{k}` {len(v)}/{len(variants)}" for k, v in sorted(below.items()) if k != best) + note
        out.append((what, ok, ev))

    sizes = [v for v in FORMATION_SIZE_VARIANTS if v in variants]
    what = ("a shipped 5-follower model runs on " + " and ".join(f"`{_short(v)}`" for v in sizes)
            + " (velocity-mode variants) and completes every seed on each")
    five = [r for r in learned if r.get("agents") == 5]
    if not sizes or not five:
        out.append((what, None, ("no such variant" if not sizes else "no 5-follower model evaluated") + note))
    else:
        evs, ok = [], False
        for r in five:
            cs = [results["cells"].get(r["label"], {}).get(v) or {} for v in sizes]
            all_done = all("completed" in c and c["completed"] == c["seeds"] for c in cs)
            ok = ok or all_done
            parts = []
            for v, c in zip(sizes, cs):
                if "completed" not in c:
                    parts.append(f"{_short(v)} {c.get('refused') or c.get('not_evaluated') or 'not run'}")
                else:
                    tail = _ended_text(c)
                    parts.append(f"{_short(v)} {c['completed']}/{c['seeds']}" + (f" ({tail})" if tail else ""))
            evs.append(f"`{r['label']}`: " + ", ".join(parts))
        out.append((what, ok, "; ".join(evs) + note))
    return out


def _num(x: float | None) -> str:
    return "—" if x is None else f"{x:.4f}"


def _ratio(x: float | None, ref: float | None) -> str:
    return "—" if x is None or ref is None or ref == 0 else f"{x / ref:.2f}x"


def _completed_text(c: Mapping[str, Any] | None) -> str:
    if c is None:
        return "—"
    if "completed" not in c:
        return "refused" if "refused" in c else "not evaluated"
    tags = []
    coll = sum(1 for e in c["early"] if e["ended"] == "collision")
    div = sum(1 for e in c["early"] if e["ended"] in ("diverged", "policy"))
    if coll:
        tags.append(f"{coll} coll.")
    if div:
        tags.append(f"{div} div.")
    return f"{c['completed']}/{c['seeds']}" + (f" ({', '.join(tags)})" if tags else "")


def section(results: Mapping[str, Any], command: str | None = None) -> str:
    """The markdown section of the generalisation table (targets, matrices, one table per variant)."""
    variants = results["variants"]
    rows = results["rows"]
    head = "| policy | " + " | ".join(f"`{_short(v)}`" for v in variants) + " |\n|---|" + "---|" * len(variants)

    def matrix(fmt: Callable[[dict[str, Any], str], str]) -> str:
        lines = [head]
        for r in rows:
            if r.get("not_evaluated"):
                lines.append(f"| {_row_name(r)} | {r['not_evaluated']} |" + " |" * (len(variants) - 1))
                continue
            lines.append(f"| {_row_name(r)} | " + " | ".join(fmt(r, v) for v in variants) + " |")
        return "\n".join(lines)

    def sep_cell(r: dict[str, Any], v: str) -> str:
        c, ref = _cell(results, r["label"], v), _cell(results, REFERENCE, v)
        if c is None:
            return _completed_text(results["cells"].get(r["label"], {}).get(v))
        if c["separation_m"] is None:
            return "—"
        rel = "" if r["label"] == REFERENCE else f" ({_ratio(c['separation_m'], ref and ref['separation_m'])})"
        return _num(c["separation_m"]) + rel

    def brg_cell(r: dict[str, Any], v: str) -> str:
        c = _cell(results, r["label"], v)
        return _completed_text(results["cells"].get(r["label"], {}).get(v)) if c is None else _num(c["bearing_rad"])

    tg = ["| target | met | measured |", "|---|---|---|"]
    for what, ok, ev in targets(results):
        tg.append(f"| {what} | {'not evaluated' if ok is None else '**met**' if ok else '**missed**'} | {ev} |")
    listing = ["| variant | followers | what it changes |", "|---|---|---|"]
    for v in variants:
        what = results["descriptions"][v].removeprefix("Held-out: ")
        listing.append(f"| `{v}` | {results['followers'][v]} | {what} |")
    per_variant = []
    for v in variants:
        ref = _cell(results, REFERENCE, v)
        t = [f"#### `{v}`", "",
             "| policy | completed | diverged | collisions | mean separation (m) | vs reference | mean bearing (rad) "
             "| episodes that ended early |", "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            raw = results["cells"].get(r["label"], {}).get(v)
            if r.get("not_evaluated") or raw is None or "completed" not in raw:
                why = r.get("not_evaluated") or (raw or {}).get("refused") or (raw or {}).get("not_evaluated") or "—"
                t.append(f"| {_row_name(r)} | {why} | | | | | | |")
                continue
            c = raw
            t.append(f"| {_row_name(r)} | {c['completed']}/{c['seeds']} | {c['diverged']}/{c['seeds']} | "
                     f"{c['collisions']} | {_num(c['separation_m'])} | "
                     f"{_ratio(c['separation_m'], ref and ref['separation_m'])} | {_num(c['bearing_rad'])} | "
                     f"{_ended_text(c) or '—'} |")
        per_variant.append("\n".join(t))
    cmd = f"`{command}`" if command else "the leaderboard's command"
    intro = (
        "Every shipped model and the analytic rows on the held-out test set: the scenario files of "
        "`configs/heldout/`, loaded by name (`rise_formation_env.parallel_env(\"heldout/sinusoid\")`, "
        "`rise-formation evaluate --scenario heldout/sinusoid`), each a variant of `rl_followers` that no "
        "training used (the learned models trained on `rl_followers` or `rl_train_turns`, see their "
        "`meta.json`), in velocity mode with actions in [-1, 1] so that every shipped velocity-mode model "
        f"accepts it. Seeds {results['seeds']}, one episode each. An episode is completed when it runs its whole "
        "horizon: a collision or a divergence ends it. Errors: steady-state means (last half of the run) over "
        "the followers and the completed seeds (none when no seed completed); \"vs reference\" divides by "
        f"`{REFERENCE}` on the same variant. A model trained from several training seeds (its shipped folder "
        "and the replicates `<name>-seed<k>`) is one row, \"mean over k training seeds\": its episodes are "
        "every (training seed, evaluation seed) pair, its errors the mean over the runs of each run's, and the "
        "targets are judged on it. The five-follower models drive the seven followers of "
        "`column_8` and the 23 of `large_wedge_24` with one network on each follower's own observation "
        "(`shared_policy` in `meta.json`). In velocity mode the analytic rows all return the kinematic command "
        "of eq. (10), tracked by the env's PI loop, so they agree up to their avoidance settings and the slot "
        "they track (`nn_rise/stabilised_chain`: the trailing slot, string-stable in a deep formation tree; "
        "the others: the slot (5) as printed, whose every tier amplifies heading motion in `column_8` and "
        "`large_wedge_24`, see docs/controllers.md).")
    cpu = results.get("cpu_time_s")
    timing = (f"Regenerated with the rest of this page by {cmd}: {results['tasks']} evaluations on "
              f"{results['workers']} worker process(es) in {results['wall_time_s']:.0f} s wall"
              + ("" if cpu is None else f", {cpu:.0f} CPU-s") + f" ({os.cpu_count()} CPUs; a machine shared "
              "with other jobs makes the wall time longer than the CPU time over the workers).")
    return "\n\n".join([
        "## Generalisation: the held-out test set", intro, "\n".join(listing),
        "### Targets of the generalisation table", "\n".join(tg),
        "### Completed episodes", "Completed / seeds; the others ended by a collision (coll.) or a divergence (div.).",
        matrix(lambda r, v: _completed_text(results["cells"].get(r["label"], {}).get(v))),
        "### Mean separation error (m)", f"In parentheses: against `{REFERENCE}` on the same variant.",
        matrix(sep_cell),
        "### Mean bearing error (rad)", matrix(brg_cell),
        "### Per variant", "\n\n".join(per_variant),
        timing,
    ]) + "\n"


def generalisation_section(folders: Sequence[str] | None = None, seeds: str = "100-104",
                           max_cycles: int | None = None, workers: int | None = None,
                           command: str | None = None, progress: Callable[[str], None] = print) -> str:
    """:func:`measure` then :func:`section`: the markdown the leaderboard appends to its page."""
    return "\n" + section(measure(folders, seeds, max_cycles, workers, progress=progress), command)


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None, help="write the section to this file (default: print it)")
    p.add_argument("--seeds", default="100-104", help="evaluation seeds (default 100-104)")
    p.add_argument("--max-cycles", type=int, default=None, help="shorter episodes (smoke tests only)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: the CPUs)")
    p.add_argument("--variants", default=None,
                   help="comma-separated held-out scenarios (default: every one of configs/heldout/)")
    args = p.parse_args(argv)
    variants = None if not args.variants else [v.strip() for v in args.variants.split(",") if v.strip()]
    results = measure(None, args.seeds, args.max_cycles, args.workers, variants)
    command = "python baselines/generalisation.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = section(results, command.rstrip())
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
        print(f"wrote {args.out}")
    else:
        print(text)
    return text


if __name__ == "__main__":
    main()
