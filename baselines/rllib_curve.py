"""Plot an RLlib model folder's learning curve (``train_history.json``) and print its summary line.

``baselines/train_rllib.py`` writes ``train_history.json`` (one row per PPO iteration: the
training episode return summed over the followers, the episode length, agent-steps, wall and
CPU seconds) and the same curve as ``progress.csv`` in SB3's column names (per-follower return),
which the leaderboard's learning-curve figure reads. This script draws the return and length
against agent-steps::

    python baselines/rllib_curve.py baselines/models/rllib_ppo --out docs/figures/rllib_ppo_curve.png

and prints the sentence ``docs/learning.md`` quotes (final and best return, length, budget).
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def load_history(folder: str) -> list[dict]:
    path = os.path.join(folder, "train_history.json")
    if not os.path.isfile(path):
        raise SystemExit(f"{path}: missing (written by baselines/train_rllib.py)")
    with open(path, encoding="utf-8") as fh:
        rows = json.load(fh)
    return [r for r in rows if r.get("episode_return_mean") is not None]


def summary(folder: str, rows: list[dict]) -> str:
    """One sentence: the return/length at the end and the best, with budget and times."""
    last = rows[-1]
    best = max(rows, key=lambda r: r["episode_return_mean"])
    cpu = f", {last['cpu_s'] / 60:.1f} min CPU" if last.get("cpu_s") is not None else ""
    extra = {}
    meta_path = os.path.join(folder, "meta.json")
    if os.path.isfile(meta_path):
        with open(meta_path, encoding="utf-8") as fh:
            extra = json.load(fh).get("extra") or {}
    scale, bonus = extra.get("reward_scale", 1.0), extra.get("alive_bonus", 0.0)
    reward = f"{scale:g} × (reward + {bonus:g})" if scale != 1.0 or bonus else "reward"
    return (f"`{os.path.basename(os.path.abspath(folder))}`: training episode return (sum over the followers of "
            f"{reward}) {last['episode_return_mean']:.0f} and length {last['episode_len_mean']:.0f} "
            f"samples at the end ({last['agent_steps']:,} agent-steps, {last['wall_s'] / 60:.1f} min wall{cpu}); "
            f"best {best['episode_return_mean']:.0f} (length {best['episode_len_mean']:.0f}) at "
            f"{best['agent_steps']:,} agent-steps.")


def plot(rows: list[dict], path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["agent_steps"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.0, 3.4))
    ax.plot(x, [r["episode_return_mean"] for r in rows], color="C0")
    ax.set_xlabel("agent-steps")
    ax.set_ylabel("training episode return (5 followers)", color="C0")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(x, [r["episode_len_mean"] for r in rows], color="C1", alpha=0.8)
    ax2.set_ylabel("episode length (samples)", color="C1")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder", help="RLlib model folder (with train_history.json)")
    p.add_argument("--out", default=None, help="PNG to write (default: only print the summary)")
    args = p.parse_args(argv)
    rows = load_history(args.folder)
    if not rows:
        raise SystemExit(f"{args.folder}: train_history.json has no iteration with a finished episode")
    if args.out:
        plot(rows, args.out, f"RLlib PPO on rl_followers ({os.path.basename(os.path.abspath(args.folder))})")
    print(summary(args.folder, rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
