"""Learning curves of BenchMARL model folders from the ``progress.csv`` that ``train_benchmarl.py`` keeps.

Three panels against agent-steps, one line per folder: the mean length of the
training episodes that ended in each collected batch (2000 samples = the full
40 s), the fraction of them that ended by divergence, and the mean absolute
separation error over the batch. Training episodes are stochastic (exploration
noise); the leaderboard scores the deterministic policy of the final model.

Usage::

    python baselines/plot_benchmarl_curves.py --out docs/figures/benchmarl_curves.png \\
        baselines/models/mappo baselines/models/ippo docs/figures/data/benchmarl_mappo_shared_critic.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import os


def read_progress(folder: str) -> list[dict]:
    """The rows of ``folder/progress.csv`` (or of ``folder`` itself, a ``.csv`` kept from a run that
    was not shipped); ``SystemExit`` naming the file if it is missing."""
    path = folder if folder.endswith(".csv") else os.path.join(folder, "progress.csv")
    if not os.path.isfile(path):
        raise SystemExit(f"plot_benchmarl_curves: {path}: missing (written by baselines/train_benchmarl.py)")
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _label(folder: str) -> str:
    if folder.endswith(".csv"):
        return os.path.splitext(os.path.basename(folder))[0] + " (not shipped)"
    name = os.path.basename(os.path.normpath(folder))
    try:
        with open(os.path.join(folder, "meta.json"), encoding="utf-8") as fh:
            meta = json.load(fh)
        return f"{name} ({meta['algorithm']}, {meta['train_wall_time_s'] / 60:.1f} min)"
    except (OSError, KeyError, ValueError):
        return name


def plot(folders: list[str], out: str, smooth: int = 5) -> str:
    """Write the figure to ``out`` and return the path; ``smooth``: moving-average window in batches."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (("rollout/ep_len_mean", "training episode length (samples)"),
              ("rollout/diverged_fraction", "ended episodes that diverged"),
              ("formation/abs_separation_error", "mean |separation error| (m)"))
    fig, axes = plt.subplots(1, len(panels), figsize=(12.6, 3.3))
    for folder in folders:
        rows = read_progress(folder)
        for ax, (key, _) in zip(axes, panels):
            pts = [(int(float(r["time/total_timesteps"])), float(r[key])) for r in rows if r.get(key) not in (None, "")]
            if not pts:
                continue
            ys = [p[1] for p in pts]
            sm = [sum(ys[max(0, i - smooth + 1):i + 1]) / len(ys[max(0, i - smooth + 1):i + 1]) for i in range(len(ys))]
            ax.plot([p[0] for p in pts], sm, label=_label(folder))
    for ax, (key, title) in zip(axes, panels):
        ax.set_xlabel("agent-steps")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[2].set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folders", nargs="+", help="model folders with a progress.csv, or such .csv files")
    p.add_argument("--out", default="runs/benchmarl_curves.png", help="PNG (default runs/benchmarl_curves.png)")
    p.add_argument("--smooth", type=int, default=5, help="moving average over this many batches (default 5)")
    args = p.parse_args(argv)
    path = plot(args.folders, args.out, args.smooth)
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main()
