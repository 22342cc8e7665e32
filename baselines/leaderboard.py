"""The leaderboard: analytic controllers and every shipped learned policy on the same metrics.

One maintainer command regenerates ``docs/leaderboard.md``, the learning-curve
figure and (with ``--readme``) the README's generated ``leaderboard`` block::

    python baselines/leaderboard.py --out docs/leaderboard.md --readme README.md

Rows: the analytic controllers (``nn_rise`` stabilised and stabilised_high_gain,
``nn``, ``computed_torque``), the zero-correction residual (the reference it
wraps, through the residual code path), a no-feedback baseline (every follower
holds its leader's velocity) and every model folder under ``baselines/models/``.
All run on ``--scenario`` (default ``rl_followers``) and ``--seeds`` (default
``100-104``), which training never used (checked against each model's
``meta.json``). The learned baselines' targets (:func:`targets`: completion, errors against the
reference, training budget) are evaluated from these numbers.

The model rows need the extra their folders need (``rise_formation_env.learning.model_folders.
model_requirements``: ``rl``, torch and safetensors, for the weights-only folders shipped here; an
older-format folder its library's extra); the command prints them first, and a row whose extra is
missing is marked "not evaluated (needs the X extra: pip install ...)" in the tables while every other
row is evaluated.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import sys
import time
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HERE = os.path.dirname(os.path.abspath(__file__))
MODELS = os.path.join(HERE, "models")

from rise_formation_env.bench.formatting import mean_std_text  # noqa: E402  (the package beside this folder)

#: (label, controller, variant) of the analytic rows.
ANALYTIC = (
    ("nn_rise/stabilised", "nn_rise", "stabilised"),
    ("nn_rise/stabilised_high_gain", "nn_rise", "stabilised_high_gain"),
    ("nn/stabilised_high_gain", "nn", "stabilised_high_gain"),
    ("computed_torque/stabilised", "computed_torque", "stabilised"),
)
#: the reference the targets compare with.
REFERENCE = "nn_rise/stabilised_high_gain"
#: training budget of a headline model, s (a target: a shipped model trains within it).
WALL_LIMIT_S = 30 * 60


def _zero_residual(env):
    from rise_formation_env import controllers
    from rise_formation_env.learning.residual import ResidualPolicy, zero_correction

    ref = controllers.make("nn_rise", env, variant="stabilised_high_gain", physical_actions=True)
    return ResidualPolicy(ref, zero_correction, (0.3, 0.5), env.action_map.high, action_map=env.action_map)


def _hold(env):
    from rise_formation_env.learning.residual import HoldLeaderPolicy

    return HoldLeaderPolicy(env)


def _mean_sep(r: dict) -> float | None:
    vals = [r["per_follower"][f]["separation_error_m"] for f in sorted(r["per_follower"])]
    return None if any(v is None for v in vals) else float(sum(vals) / len(vals))


def _completed(r: dict) -> int:
    """Seeds that ran the whole horizon (an episode ended early by a collision or divergence did not)."""
    return len(r["completed_seeds"])


def _models() -> list[str]:
    if not os.path.isdir(MODELS):
        return []
    return sorted(os.path.join(MODELS, d) for d in os.listdir(MODELS)
                  if os.path.isfile(os.path.join(MODELS, d, "meta.json")))


def _install_hint(extra: str) -> str:
    return f'pip install "rise-formation-env[{extra}]"'


def required_extras() -> dict[str, list[str]]:
    """``extra -> labels of the shipped model rows that need it`` (the analytic rows need none)."""
    from rise_formation_env.learning.model_folders import model_requirements, read_meta

    out: dict[str, list[str]] = {}
    for folder in _models():
        meta = read_meta(folder)
        out.setdefault(model_requirements(meta)[0] or "?", []).append(meta.name)
    return out


def extras_note() -> str:
    """One line per extra the model rows need, and whether it is importable here."""
    from rise_formation_env.learning.model_folders import missing_extra, read_meta

    lines = []
    metas = [read_meta(f) for f in _models()]
    for extra, labels in sorted(required_extras().items()):
        miss = sorted({m for meta in metas if meta.name in labels for m in (missing_extra(meta) or ("", []))[1]})
        state = f"MISSING here ({', '.join(miss)}): {_install_hint(extra)}" if miss else "installed"
        lines.append(f"  extra '{extra}' for {', '.join(labels)}: {state}")
    return "\n".join(lines)


def _not_evaluated(reason: str, **row: Any) -> dict:
    return dict(row, not_evaluated=reason)


def evaluated(rows: list[dict]) -> list[dict]:
    """The rows that were evaluated (not marked ``not_evaluated``)."""
    return [r for r in rows if not r.get("not_evaluated")]


def evaluate_rows(scenario: str, seeds: str, max_cycles: int | None, progress=print) -> list[dict]:
    """Every row's evaluation (the JSON of ``EvaluationResult``) plus ``label``, ``kind`` and ``meta``.

    A model row whose extra is not installed (or whose loading raises ``ImportError``) is not
    evaluated: its row holds ``not_evaluated`` (which extra, and the install command) instead."""
    import rise_formation_env as rfe
    from rise_formation_env.bench.evaluation import parse_seeds
    from rise_formation_env.learning.model_folders import load_policy, missing_extra, read_meta

    kw = {} if max_cycles is None else {"max_cycles": max_cycles}
    rows = []
    for label, name, variant in ANALYTIC:
        progress(f"  {label}")
        r = json.loads(rfe.evaluate(name, scenario, seeds=seeds, variant=variant, keep_histories=False,
                                    **kw).to_json())
        rows.append(dict(r, label=label, kind="analytic", meta=None))
    for label, fac, kind in (("residual, zero correction", _zero_residual, "baseline"),
                             ("hold leader velocity (no feedback)", _hold, "baseline")):
        progress(f"  {label}")
        r = json.loads(rfe.evaluate(fac, scenario, seeds=seeds, keep_histories=False, **kw).to_json())
        rows.append(dict(r, label=label, kind=kind, meta=None))
    used = set(parse_seeds(seeds))
    for folder in _models():
        meta = read_meta(folder)
        clash = _train_seed_clash(meta, used)
        if clash:
            raise SystemExit(f"leaderboard: {folder}: evaluation seeds {sorted(clash)} were training seeds")
        head = dict(label=meta.name, kind=meta.kind, meta=meta.to_dict(), folder=folder)
        miss = missing_extra(meta)
        if miss:
            why = f"not evaluated (needs the '{miss[0]}' extra: {_install_hint(miss[0])})"
            progress(f"  {meta.name} ({meta.kind}/{meta.algorithm}): {why}")
            rows.append(_not_evaluated(why, **head))
            continue
        progress(f"  {meta.name} ({meta.kind}/{meta.algorithm})")
        try:
            r = json.loads(rfe.evaluate(load_policy(folder), scenario, seeds=seeds, keep_histories=False,
                                        **kw).to_json())
        except ImportError as exc:  # e.g. an installed but incompatible release of the extra
            why = f"not evaluated ({exc})"
            progress(f"  {meta.name}: {why}")
            rows.append(_not_evaluated(why, **head))
            continue
        rows.append(dict(r, **head))
    return rows


def robustness(rows: list[dict], scenario: str, seeds: str, max_cycles: int | None) -> str:
    """The reference and every shipped model on further unseen seeds: completed episodes and mean separation."""
    import rise_formation_env as rfe
    from rise_formation_env.bench.evaluation import parse_seeds
    from rise_formation_env.learning.model_folders import load_policy

    kw = {} if max_cycles is None else {"max_cycles": max_cycles}
    used = set(parse_seeds(seeds))
    t = [f"| policy | completed on seeds {seeds} | diverged (first at) | mean separation (m) | vs reference |",
         "|---|---|---|---|---|"]
    ref_mean = None
    for r in [next(r for r in rows if r["label"] == REFERENCE)] + [r for r in rows if r["meta"] is not None]:
        from rise_formation_env.learning.model_folders import read_meta

        if r.get("not_evaluated"):
            t.append(f"| {r['label']} | {r['not_evaluated']} | | | |")
            continue
        if r["meta"] is None:
            res = rfe.evaluate("nn_rise", scenario, seeds=seeds, variant="stabilised_high_gain", keep_histories=False,
                               **kw)
        else:
            if _train_seed_clash(read_meta(r["folder"]), used):
                raise SystemExit(f"leaderboard: {r['folder']}: robustness seeds overlap its training seeds")
            res = rfe.evaluate(load_policy(r["folder"]), scenario, seeds=seeds, keep_histories=False, **kw)
        d = json.loads(res.to_json())
        m = _mean_sep(d)
        ref_mean = m if ref_mean is None else ref_mean
        first = min((p["time_s"] for p in d["diverged"]["per_seed"] if p["diverged"] and p["time_s"] is not None),
                    default=None)
        t.append(f"| {r['label']} | {_completed(d)}/{len(d['seeds'])} | {d['diverged']['count']}"
                 f"{'' if first is None else f' ({first:.1f} s)'} | {mean_std_text(m)} | "
                 f"{'—' if m is None or ref_mean is None else f'{m / ref_mean:.2f}x'} |")
    return "\n".join(t)


def _train_seed_clash(meta: Any, used: set[int]) -> set[int]:
    """Evaluation seeds inside the training seed range written in ``meta.train_seeds``."""
    import re

    m = re.search(r"seeds (\d+)-(\d+)", meta.train_seeds)
    if not m:
        return set()
    lo, hi = int(m.group(1)), int(m.group(2))
    return {s for s in used if lo <= s <= hi}


def targets(rows: list[dict]) -> list[tuple[str, bool | None, str]]:
    """The learned baselines' targets: ``(target, met, evidence)``, computed from the rows (``met`` is
    ``None`` for a row that was not evaluated)."""
    by = {r["label"]: r for r in rows}
    ref = by[REFERENCE]
    ref_sep = {f: v["separation_error_m"] for f, v in ref["per_follower"].items()}
    ref_mean = _mean_sep(ref)
    learned = [r for r in evaluated(rows) if r["meta"] is not None]
    out = [(f"`{r['label']}` ({r['kind']}): its targets", None, r["not_evaluated"])
           for r in rows if r.get("not_evaluated")]
    scratch = [r for r in learned if r["kind"] == "sb3"]
    if not scratch:
        out.append(("from-scratch PPO/SAC: 5/5 complete, separation <= 3x the reference for every follower",
                    False, "no from-scratch model is shipped"))
    for r in scratch:
        n = len(r["seeds"])
        ratios = {f: (None if v["separation_error_m"] is None else v["separation_error_m"] / ref_sep[f])
                  for f, v in r["per_follower"].items()}
        ok = _completed(r) == n and all(x is not None and x <= 3.0 for x in ratios.values())
        ev = f"{_completed(r)}/{n} complete; separation / reference: " + ", ".join(
            f"{f} {'—' if x is None else f'{x:.2f}x'}" for f, x in sorted(ratios.items()))
        out.append((f"from-scratch `{r['label']}`: 5/5 complete, separation <= 3x the reference for every follower",
                    ok, ev))
    for r in [r for r in learned if r["kind"] == "residual"]:
        n, m = len(r["seeds"]), _mean_sep(r)
        ratio = None if m is None else m / ref_mean
        ok = _completed(r) == n and ratio is not None and ratio <= 0.9
        out.append((f"residual `{r['label']}`: 5/5 complete, mean separation over F1..F5 <= 0.9x the reference",
                    ok, f"{_completed(r)}/{n} complete; mean separation {mean_std_text(m)} m vs "
                        f"{mean_std_text(ref_mean)} m = {'—' if ratio is None else f'{ratio:.3f}x'}"))
    if not any(r["kind"] == "residual" for r in learned):
        out.append(("residual: 5/5 complete, mean separation <= 0.9x the reference", False, "no residual model"))
    bcs = [r for r in learned if r["kind"] == "bc"]
    for r in bcs:
        n = len(r["seeds"])
        out.append((f"behaviour-cloned `{r['label']}`: 5/5 complete", _completed(r) == n,
                    f"{_completed(r)}/{n} complete"))
    if not bcs:
        out.append(("behaviour-cloned: 5/5 complete", False, "no bc model"))
    for r in learned:
        w = r["meta"]["train_wall_time_s"]
        out.append((f"`{r['label']}` trains in <= 30 min wall (meta.json)", w <= WALL_LIMIT_S,
                    f"{w:.0f} s = {w / 60:.1f} min"))
    return out


def tables(rows: list[dict], seeds: str) -> dict[str, str]:
    """Markdown tables: ``summary``, ``separation``, ``bearing``, ``targets``."""
    followers = sorted(evaluated(rows)[0]["per_follower"])
    ref_mean = _mean_sep(next(r for r in rows if r["label"] == REFERENCE))
    head = ("| policy | kind | completed | diverged (first at) | collisions | mean separation (m) | vs reference "
            "| training budget |\n|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        if r.get("not_evaluated"):
            lines.append(f"| {r['label']} | {r['kind']}/{r['meta']['algorithm']} | {r['not_evaluated']} "
                         "| | | | | |")
            continue
        n, d = len(r["seeds"]), r["diverged"]
        first = min((p["time_s"] for p in d["per_seed"] if p["diverged"] and p["time_s"] is not None), default=None)
        m = _mean_sep(r)
        if r["meta"]:
            mt = r["meta"]
            budget = f"{mt['agent_steps']:,} agent-steps, {mt['train_wall_time_s'] / 60:.1f} min"
        else:
            budget = "— (analytic)" if r["kind"] == "analytic" else "— (no training)"
        lines.append(f"| {r['label']} | {r['kind'] if not r['meta'] else r['kind'] + '/' + r['meta']['algorithm']} "
                     f"| {_completed(r)}/{n} | {d['count']}/{n}"
                     f"{'' if first is None else f' ({first:.1f} s)'} | {r['collisions']['total']} | "
                     f"{mean_std_text(m)} | {'—' if m is None else f'{m / ref_mean:.2f}x'} | {budget} |")
    out = {"summary": "\n".join(lines)}
    for key, name, unit in (("separation", "separation_error_m", "m"), ("bearing", "bearing_error_rad", "rad")):
        t = [f"| policy | " + " | ".join(followers) + " |", "|---|" + "---|" * len(followers)]
        for r in rows:
            if r.get("not_evaluated"):
                t.append(f"| {r['label']} | {r['not_evaluated']} |" + " |" * (len(followers) - 1))
                continue
            pf = r["per_follower"]
            t.append(f"| {r['label']} | "
                     + " | ".join(mean_std_text(pf[f][name], pf[f][name + "_std"]) for f in followers) + " |")
        out[key] = "\n".join(t)
    tg = ["| target | met | measured |", "|---|---|---|"]
    for what, ok, ev in targets(rows):
        tg.append(f"| {what} | {'not evaluated' if ok is None else '**met**' if ok else '**missed**'} | {ev} |")
    out["targets"] = "\n".join(tg)
    return out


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
        with open(os.path.join(r["folder"], "progress.csv"), newline="", encoding="utf-8") as fh:
            data = list(csv.DictReader(fh))
        if r["kind"] == "bc":
            x = [int(d["epoch"]) for d in data]
            y = [float(d["train/loss"]) for d in data]
            ax.semilogy(x, y, "o-", ms=3)
            ax.set_xlabel("epoch")
            ax.set_ylabel("MSE of the scaled command")
        else:
            pts = [(int(float(d["time/total_timesteps"])), float(d["rollout/ep_rew_mean"])) for d in data
                   if d.get("rollout/ep_rew_mean") not in (None, "")]
            ax.plot([p[0] for p in pts], [p[1] for p in pts])
            ax.set_xlabel("agent-steps")
            ax.set_ylabel("training episode return")
        mt = r["meta"]
        ax.set_title(f"{r['label']} ({mt['kind']}/{mt['algorithm']}, {mt['train_wall_time_s'] / 60:.1f} min)",
                     fontsize=9)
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


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="docs/leaderboard.md", help="the leaderboard file (default docs/leaderboard.md)")
    p.add_argument("--figure", default=None, help="learning-curve PNG (default: figures/learning_curves.png beside --out)")
    p.add_argument("--readme", default=None, help="also rewrite this README's leaderboard block")
    p.add_argument("--scenario", default="rl_followers")
    p.add_argument("--seeds", default="100-104", help="evaluation seeds (never training seeds; default 100-104)")
    p.add_argument("--max-cycles", type=int, default=None, help="shorter episodes (smoke tests only)")
    p.add_argument("--robustness-seeds", default="105-119",
                   help="further unseen seeds for the reference and the learned models ('' for none)")
    args = p.parse_args(argv)
    from rise_formation_env.learning.model_folders import source_commit

    t0 = time.perf_counter()
    command = "python baselines/leaderboard.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    commit = source_commit(HERE)
    print(f"leaderboard: {args.scenario}, seeds {args.seeds}")
    print("the learned rows need these extras (the analytic rows none):\n" + extras_note())
    rows = evaluate_rows(args.scenario, args.seeds, args.max_cycles)
    skipped = [r for r in rows if r.get("not_evaluated")]
    t = tables(rows, args.seeds)
    robust = robustness(rows, args.scenario, args.robustness_seeds, args.max_cycles) if args.robustness_seeds else ""
    fig = args.figure or os.path.join(os.path.dirname(os.path.abspath(args.out)), "figures", "learning_curves.png")
    fig_written = learning_curves(rows, fig)
    rel_fig = os.path.relpath(fig, os.path.dirname(os.path.abspath(args.out))) if fig_written else None
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    header = (f"*Generated by `{command}` at source commit `{commit}` on {stamp} ({os.cpu_count()} CPUs); "
              "do not edit by hand.*")
    seeds_note = (f"Scenario `{args.scenario}`, evaluation seeds {args.seeds}: training never used them "
                  "(each model's training seeds are in its `meta.json` and in the table below). Errors: "
                  "steady-state means (last half of the run) over the seeds, ± the standard deviation over "
                  "seeds; a diverged seed has no errors and is excluded from the means.")
    velocity_note = ("In velocity mode (`rl_followers`) every analytic controller returns the kinematic "
                     "command `v_c` of eq. (10) and the env's PI loop tracks it; the torque laws (NN/RISE, NN, "
                     "computed torque) are not used, so the analytic rows agree up to their avoidance settings.")
    budgets = ["| model | trained on | training seeds | agent-steps | wall time | command |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["meta"]:
            m = r["meta"]
            budgets.append(f"| {m['name']} | {m['scenario']} | {m['train_seeds']} | {m['agent_steps']:,} | "
                           f"{m['train_wall_time_s']:.0f} s | `{m['command']}` |")
    machine = ("Wall times were measured on a 2-core machine shared with other jobs, so they are upper bounds "
               "(each `meta.json` records the load average at the end of training).")
    doc = "\n\n".join([
        "# Leaderboard: learned policies against the analytic controllers", header, seeds_note, velocity_note,
        "## Targets of the learned baselines", t["targets"],
        "## Summary", t["summary"],
        "## Separation error per follower (m)", t["separation"],
        "## Bearing error per follower (rad)", t["bearing"],
        *(["## Robustness: further unseen seeds",
            f"The reference and the learned models on seeds {args.robustness_seeds} (not training seeds either; "
            "the targets above use the leaderboard seeds only).", robust] if robust else []),
        "## Training budgets", "\n".join(budgets), machine,
        ("## Learning curves\n\n" + f"![learning curves]({rel_fig})\n\nFrom each model's `progress.csv` "
         "(SB3's CSV log; for behaviour cloning the training loss per epoch).\n\n" + curve_notes(rows))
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
              + "; ".join(f"{r['label']}: {r['not_evaluated']}" for r in skipped), file=sys.stderr)
    if args.readme:
        block = "\n\n".join([header, seeds_note, t["targets"], t["summary"],
                             f"Per-follower errors, budgets and learning curves: "
                             f"[{os.path.relpath(args.out, os.path.dirname(os.path.abspath(args.readme)))}]"
                             f"({os.path.relpath(args.out, os.path.dirname(os.path.abspath(args.readme)))})."])
        write_readme_block(args.readme, block)
        print(f"wrote the leaderboard block of {args.readme}")
    return doc


if __name__ == "__main__":
    main()
