"""The single PettingZoo ParallelEnv beside MPE2 ``simple_spread`` (6 agents), side by side in one run.

The ParallelEnv row of ``benchmarks/throughput.py`` (same workload: ``paper_scenario2``, 6 robots,
random torques from a pre-drawn pool, finished episodes reset; MPE2 ``simple_spread``, 6 agents,
continuous actions), but the configurations run in *interleaved* rounds, each round in a fresh
subprocess, and the best round of each is kept: on a shared machine the ratio ours / mpe2 then
compares rounds taken at the same time. ``--baseline SRC`` adds the same ParallelEnv from another
source tree (e.g. a worktree of the previous commit), so a change can be measured against the code
before it in the same run.

``--parts`` instead splits one ``step()`` of ours into its parts, in CPU time of this thread (best of
7 rounds each, same workload): the compiled kernel call (``core.step_raw`` on the env's own action
buffer, the call bound by ``FormationCore.bind_actions``), the per-agent info dicts
(``InfoBuilder.agent_dicts``), the observation dict, and the rest of ``step()`` (reading and checking
the actions, rewards, terminations, resets of finished episodes). Parts measured alone run with warm
caches, so they sum to less than the whole step.

Usage::

    python benchmarks/parallel_env.py                           # ours vs mpe2, 5 rounds of 2 s
    python benchmarks/parallel_env.py --baseline /path/to/old/checkout --rounds 7
    python benchmarks/parallel_env.py --parts

Needs the ``bench`` extra for MPE2 (``pip install "rise-formation-env[bench]"``). Writes nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def _round(kind: str, seconds: float, src: str) -> dict:
    """One round of ``kind`` (``ours_parallel`` / ``mpe2``) in a subprocess importing the package from ``src``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([src, HERE] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    code = ("import json, sys, throughput as T; import rise_formation_env as r; "
            f"out = T._worker({{'kind': {kind!r}, 'seconds': {seconds!r}}}); "
            "out['package'] = r.__file__; print(json.dumps(out))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600, cwd=src)
    if p.returncode != 0:
        lines = (p.stderr or p.stdout).strip().splitlines()
        return {"error": lines[-1] if lines else f"exit code {p.returncode}"}
    return json.loads(p.stdout.strip().splitlines()[-1])


def parts(seconds: float = 1.0) -> list[str]:
    """The lines of ``--parts``: CPU microseconds per ``step()`` and per part (see the module docstring)."""
    import time

    import numpy as np

    sys.path.insert(0, HERE)
    import throughput as T

    import rise_formation_env as rfe

    env = rfe.parallel_env(T.SCENARIO)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    sp = env.action_space(env.possible_agents[0])
    pool = [{a: rng.uniform(sp.low, sp.high).astype(np.float32) for a in env.possible_agents}
            for _ in range(T.POOL)]
    k = [0]

    def step():
        env.step(pool[k[0] % T.POOL])
        k[0] += 1
        if not env.agents:
            env.reset()

    for _ in range(500):
        step()
    core, agents, builder = env.core, env.agents, env._info_builder

    def best_us(f, setup=None, n: int = 200) -> float:
        """Best of 7 rounds of CPU time per call of ``f``, calls in runs of ``n`` (``setup()`` before
        each run, untimed)."""
        best = float("inf")
        for _ in range(7):
            spent, m = 0.0, 0
            while spent < seconds / 7 or m == 0:
                if setup is not None:
                    setup()
                c0 = time.thread_time()
                for _ in range(n):
                    f()
                spent += time.thread_time() - c0
                m += n
            best = min(best, spent / m)
        return best * 1e6

    whole = best_us(step)
    # the kernel from a fresh episode every 200 calls (the pool's actions in the env's buffer, untimed)
    acts = env._actions

    def fresh():
        core.reset_raw(seeds=[0])
        env._flat[:] = np.concatenate([pool[k[0] % T.POOL][a] for a in agents])
        k[0] += 1

    kernel = best_us(lambda: core.step_raw(acts), fresh)
    fresh()
    raw = core.step_raw(acts)
    infos = best_us(lambda: builder.agent_dicts(raw, agents))
    obs = best_us(lambda: dict(zip(agents, raw.obs[0].copy())))
    rest = whole - kernel - infos - obs
    lines = [f"ParallelEnv.step, {T.SCENARIO}, {len(agents)} agents, random torques (CPU us per step, best of 7):",
             f"  step()                 {whole:7.2f}  ({1e6 / whole:,.0f} env-steps per CPU s)",
             f"  kernel call            {kernel:7.2f}",
             f"  info dicts             {infos:7.2f}",
             f"  observation dict       {obs:7.2f}",
             f"  rest of step()         {rest:7.2f}  (actions, rewards, terminations, resets; cache effects)",
             f"  load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds per configuration (default 5)")
    ap.add_argument("--seconds", type=float, default=2.0, help="timed seconds per round (default 2)")
    ap.add_argument("--baseline", default=None, metavar="SRC",
                    help="also time the ParallelEnv of the source tree SRC (a checkout of another commit)")
    ap.add_argument("--parts", action="store_true", help="split one step() of ours into its parts (CPU time)")
    args = ap.parse_args(argv)
    if args.parts:
        print("\n".join(parts(args.seconds)))
        return 0
    configs = [("ours", "ours_parallel", ROOT), ("mpe2", "mpe2", ROOT)]
    if args.baseline:
        configs.insert(1, ("baseline", "ours_parallel", os.path.abspath(args.baseline)))
    best: dict[str, dict] = {}
    for k in range(args.rounds):
        for label, kind, src in configs:
            r = _round(kind, args.seconds, src)
            if "error" in r:
                print(f"{label}: {r['error']}", file=sys.stderr)
                return 1
            print(f"round {k + 1}/{args.rounds}  {label:<9s} {r['env_steps_per_s']:10.0f} env-steps/s "
                  f"({r['env_steps_per_cpu_s']:10.0f} per CPU s)  {r['package']}", flush=True)
            for key in ("env_steps_per_s", "env_steps_per_cpu_s"):
                best.setdefault(label, {})
                best[label][key] = max(best[label].get(key, 0.0), r[key])
    for key, what in (("env_steps_per_s", "wall"), ("env_steps_per_cpu_s", "CPU time of the process")):
        print(f"\nbest round of each, {what} (env-steps/s, us/step):")
        for label, _, _ in configs:
            rate = best[label][key]
            print(f"  {label:<9s} {rate:10.0f}  {1e6 / rate:6.1f} us")
        m = best["mpe2"][key]
        print(f"  ours / mpe2 = {best['ours'][key] / m:.1f}x"
              + (f"; baseline / mpe2 = {best['baseline'][key] / m:.1f}x; ours / baseline = "
                 f"{best['ours'][key] / best['baseline'][key]:.2f}x" if args.baseline else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
