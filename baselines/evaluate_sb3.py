"""Score a saved SB3 model on the benchmark (Table II metrics), beside a reference controller.

Example::

    python baselines/evaluate_sb3.py runs/ppo --algo ppo --seeds 0-4 --compare nn_rise:stabilised_high_gain \
        --json out/ppo_eval.json

Prints both tables; writes nothing unless ``--json`` is given (missing folders
are created). ``--readme`` (the README's baselines block, whose header then
names the training command from ``RUN/metrics.json`` and this command, budgets
included) is for the maintainer step of ``docs/MAINTAINING.md`` only.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _command(args) -> str:
    """This evaluation's command with its whole budget (defaults spelled out), without output options."""
    compare = args.compare or "''"
    return (f"python baselines/evaluate_sb3.py {args.run} --algo {args.algo} --scenario {args.scenario} "
            f"--seeds {args.seeds}" + ("" if args.max_cycles is None else f" --max-cycles {args.max_cycles}")
            + f" --compare {compare}")


def _train_command(run: str) -> str | None:
    """The training command recorded by ``train_sb3.py`` in ``RUN/metrics.json`` (``None`` if absent)."""
    try:
        with open(os.path.join(run, "metrics.json"), encoding="utf-8") as fh:
            return json.load(fh).get("train_command")
    except (OSError, ValueError):
        return None


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", help="folder written by train_sb3.py (model.zip, vecnormalize.pkl)")
    p.add_argument("--algo", default="ppo")
    p.add_argument("--scenario", default="rl_followers")
    p.add_argument("--seeds", default="0-4")
    p.add_argument("--max-cycles", type=int, default=None)
    p.add_argument("--compare", default="nn_rise:stabilised_high_gain",
                   help="reference controller NAME[:VARIANT] run on the same scenario and seeds ('' for none)")
    p.add_argument("--json", default=None, metavar="PATH", help="write both results to this JSON file")
    p.add_argument("--readme", default=None, metavar="PATH",
                   help="maintainers: also write both tables into this README's baselines block")
    args = p.parse_args(argv)

    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import VecNormalize

    import rise_formation_env as rfe
    from rise_formation_env.vector import make_sb3_vec_env

    from baselines.sb3_policy import SB3Policy

    model = getattr(sb3, args.algo.upper()).load(os.path.join(args.run, "model"), device="cpu")
    norm = None
    stats = os.path.join(args.run, "vecnormalize.pkl")
    if os.path.exists(stats):
        norm = VecNormalize.load(stats, make_sb3_vec_env(args.scenario, num_envs=1))
        norm.training = False
    kw = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}
    res = rfe.evaluate(lambda env: SB3Policy(model, env, norm), args.scenario, seeds=args.seeds, **kw)
    out = {"sb3": json.loads(res.to_json()), "provenance": rfe.provenance(), "command": _command(args),
           "train_command": _train_command(args.run)}
    text = [f"SB3 {args.algo} ({os.path.basename(os.path.normpath(args.run))}):", res.table()]
    if args.compare:
        name, _, variant = args.compare.partition(":")
        ref = rfe.evaluate(name, args.scenario, seeds=args.seeds, variant=variant or None, **kw)
        text += ["", f"reference {args.compare}:", ref.table()]
        out["reference"] = json.loads(ref.to_json())
    print("\n".join(text))
    if args.readme:
        sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
        from readme_block import write_block

        train = out["train_command"] or f"(training command not recorded in {args.run}/metrics.json)"
        write_block(args.readme, "baselines", "\n".join(text), f"{train}` then `{out['command']}")
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main()
