"""Score a learned model folder on the benchmark (Table II metrics), beside a reference controller.

The model folder is the one ``train_sb3.py`` / ``train_bc.py`` write and
``baselines/models/<name>/`` ships (``meta.json``, ``weights.safetensors``);
it is loaded by :func:`rise_formation_env.learning.model_folders.load_policy`,
which checks the scenario's observation layout, action mode and agents against
``meta.json``. ``--json`` writes the schema of ``rise-formation evaluate --json``
(``controller`` = the model's name, ``variant`` = ``kind/algorithm``); with
``--compare`` the reference run is written beside it as ``OUT`` with the suffix
``.reference.json``.

Example::

    python baselines/evaluate_sb3.py baselines/models/residual --scenario rl_followers --seeds 100-104 \\
        --json residual.json --compare nn_rise:stabilised_high_gain
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("model", help="model folder (meta.json, weights.safetensors)")
    p.add_argument("--trust-model", action="store_true",
                   help="also open a folder of the older format whose weights are pickles (runs their code)")
    p.add_argument("--scenario", default=None, help="scenario (default: the model's eval scenario, or rl_followers)")
    p.add_argument("--seeds", default="100-104", help="evaluation seeds (default 100-104, never training seeds)")
    p.add_argument("--max-cycles", type=int, default=None, help="shorter episodes (smoke tests)")
    p.add_argument("--compare", default="",
                   help="also run a reference controller NAME[:VARIANT] on the same scenario and seeds")
    p.add_argument("--json", default=None, help="write the result (schema of rise-formation evaluate --json)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = p.parse_args(argv)

    import rise_formation_env as rfe
    from rise_formation_env.sim.numba_cache import reporting_compilation
    from rise_formation_env.cli import Progress
    from rise_formation_env.learning.model_folders import ModelFileError, ModelMismatchError, load_policy

    # progress on stderr (loading torch/SB3 and compiling the kernels take a while on a cold start)
    prog = Progress(enabled=not args.quiet)
    prog.line(f"evaluate_sb3: loading {args.model}")
    try:
        factory = load_policy(args.model, trust_model=args.trust_model)
        scenario = args.scenario or factory.meta.extra.get("config", {}).get("eval_scenario", "rl_followers")
        kw = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}
        prog.line(f"evaluate_sb3: {factory.meta.name} on {scenario}, seeds {args.seeds}")
        with reporting_compilation(None if args.quiet else prog.line):
            res = rfe.evaluate(factory, scenario, seeds=args.seeds, progress=prog.steps, **kw)
    except (ModelFileError, ModelMismatchError, ImportError) as exc:
        raise SystemExit(f"evaluate_sb3: {exc}") from None
    print(res.table(), flush=True)
    if args.json:
        res.to_json(args.json)
        print(f"wrote {args.json}", flush=True)
    if args.compare:
        name, _, variant = args.compare.partition(":")
        prog.line(f"evaluate_sb3: reference {args.compare} on {scenario}, seeds {args.seeds}")
        ref = rfe.evaluate(name, scenario, seeds=args.seeds, variant=variant or None, progress=prog.steps, **kw)
        print("\n" + ref.table())
        if args.json:
            path = os.path.splitext(args.json)[0] + ".reference.json"
            ref.to_json(path)
            print(f"wrote {path}")
    import json

    return json.loads(res.to_json())


if __name__ == "__main__":
    main()
