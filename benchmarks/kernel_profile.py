"""Where the batched kernel's time goes: cost per env-step of each stage, by stage-ablated builds.

Method. The fused kernel (``rise_formation_env.sim.step_kernel``) is compiled several
times from the same source with one stage switched off at compile time
(``kernels.ablated_serial_kernel(mask)``: the module's ``_ABLATE`` flag, a
numba compile-time constant, is 0 in the real kernel and prunes the stage's
code in a profiling build). Each build steps the same batch (``paper_scenario2``,
6 robots, random torques, noise and disturbances on) serially on one thread;
the builds are timed in interleaved rounds in one process (best round each),
so the machine's load drifts alike over all of them. A stage's cost is

    ns per env-step of the full build  -  ns per env-step of the build without it.

Stages: random normals (every standard normal replaced by 0), reference (its
RK4 substeps and turn rates), dynamics (PI loop and RK4 substeps of the plant),
sensing (headings, disc centres, moving circles, obstacle and robot-robot
edges), observation (geometry (5)-(6), sensed reading, observation rows and
their finite check), rewards / termination, info outputs. ``rest`` is the
build with every stage off: the loops, the per-call overhead of numba's
dispatch of the kernel's 36 arguments, clipping and state copies. ``Python
face`` is ``vector`` ``step()`` (serial kernel forced) minus the full kernel:
action conversion, output buffers, auto-reset bookkeeping, info views.

Caveat: ablation is *subtractive*, not an exact decomposition. Removing a
stage also removes what it feeds (e.g. without sensing the velocity-noise
normals are not drawn either, and the optimiser may drop loads no longer
used), and stages overlap in memory traffic, so the stage costs need not add
up to the full kernel (the table prints their sum beside it). The parallel
(``prange``) kernel does the same per-environment work split over the cores;
its row shows the whole ``step()`` with the package's serial/parallel choice.

Usage::

    python benchmarks/kernel_profile.py                  # a few minutes (8 cold compiles)
    python benchmarks/kernel_profile.py --json out/profile.json --markdown out/profile.md
    python benchmarks/throughput.py --profile            # the same, from the throughput script
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

SCENARIO = "paper_scenario2"


def _clock() -> float:
    """CPU time of the calling thread: on a shared machine other processes steal wall time, not this
    (the serial measurements run on this thread only; the tuned ``step()`` row uses the wall clock)."""
    return time.thread_time()
BATCH_SIZES = (1, 1024, 4096)
#: the batched throughput target (env-steps/s at the largest batch, all threads)
TARGET_RATE = 2_000_000


def _measure(batch_sizes, seconds: float, rounds: int) -> dict:
    import numpy as np

    from rise_formation_env.envs import vector
    from rise_formation_env.sim import step_kernel as kernels

    stages = dict(kernels.ABLATION_STAGES)
    all_off = 0
    for bit in stages.values():
        all_off |= bit
    t0 = _clock()
    builds = {"full": kernels.ablated_serial_kernel(0)}
    builds.update({name: kernels.ablated_serial_kernel(bit) for name, bit in stages.items()})
    builds["rest"] = kernels.ablated_serial_kernel(all_off)
    mask0 = np.zeros(0, dtype=bool)
    res: dict = {"batch_sizes": list(batch_sizes), "rows": {}, "compile_s": None}
    compiled = False
    for E in batch_sizes:
        venv = vector.make(SCENARIO, E)
        venv.reset(seed=0)
        core = venv.core
        rng = np.random.default_rng(0)
        hi = venv.single_action_space.high
        pool = [rng.uniform(-hi, hi, (E, venv.n_agents, 2)).astype(np.float64) for _ in range(16)]
        state = core._state_arrays()
        params = core._kparams
        out = tuple(core._new_outputs())
        snapshot = [a.copy() for a in state]
        if not compiled:
            for k in builds.values():
                k(0, mask0, pool[0], *state, *params, *out)
            res["compile_s"] = _clock() - t0
            compiled = True
        # short timed blocks (about a millisecond, at least one step), round-robin over the builds, best
        # block each: a block that another process interrupted only ever counts as slower
        steps = max(1, int(300 // E))
        restore_every = 64  # steps between restarts from the same state (random torques stay sane)
        builds_all = dict(builds, production=kernels._kernel_serial)
        best = {name: float("inf") for name in builds_all}
        done_steps = {name: 0 for name in builds_all}
        tb = _clock()
        n_rounds = 0
        while n_rounds < rounds or _clock() - tb < seconds:
            n_rounds += 1
            for name, k in builds_all.items():
                if done_steps[name] % restore_every < steps:
                    for a, s_ in zip(state, snapshot):
                        a[...] = s_
                t1 = _clock()
                for i in range(steps):
                    k(0, mask0, pool[i & 15], *state, *params, *out)
                dt = (_clock() - t1) / (steps * E)
                done_steps[name] += steps
                best[name] = min(best[name], dt)
        for a, s_ in zip(state, snapshot):
            a[...] = s_
        prod = best.pop("production")
        pool32 = [p.astype(np.float32) for p in pool]

        def face_rate(force_serial: bool) -> float:
            clock = _clock if force_serial else time.perf_counter
            v = vector.make(SCENARIO, E)
            v.reset(seed=0)
            if force_serial and v.core._tuner is not None:
                v.core._tuner.choose = lambda: False
            for i in range(10):
                v.step(pool32[i & 15])
            b = float("inf")
            t0_ = clock()
            n = 0
            while n < 10 * rounds or clock() - t0_ < seconds / 4:
                t1 = clock()
                for i in range(steps):
                    v.step(pool32[i & 15])
                b = min(b, (clock() - t1) / (steps * E))
                n += 1
            return b

        face_serial = face_rate(True)
        face_tuned = face_rate(False)
        ns = {k: v * 1e9 for k, v in best.items()}
        row = {"full_ns": ns["full"], "production_kernel_ns": prod * 1e9, "rest_ns": ns["rest"],
               "stages_ns": {name: ns["full"] - ns[name] for name in stages},
               "build_ns": ns, "step_serial_ns": face_serial * 1e9, "step_tuned_ns": face_tuned * 1e9}
        row["face_ns"] = row["step_serial_ns"] - row["production_kernel_ns"]
        res["rows"][str(E)] = row
    import numba

    from rise_formation_env.sim import backends

    res["threads"] = numba.get_num_threads()
    res["threading_layer"] = backends.active_threading_layer()
    return res


def table(res: dict) -> str:
    """The profile as a markdown table (ns per env-step, share of the full kernel)."""
    Es = res["batch_sizes"]
    rows = res["rows"]
    head = "| stage (CPU ns per env-step, 1 thread) | " + " | ".join(f"{E} env{'s' if E > 1 else ''}" for E in Es) + " |"
    lines = [head, "|---|" + "---:|" * len(Es)]

    def cells(fn):
        return " | ".join(fn(rows[str(E)]) for E in Es)

    stage_names = list(next(iter(rows.values()))["stages_ns"])
    for name in stage_names:
        lines.append(f"| {name} | " + cells(lambda r: f"{r['stages_ns'][name]:,.0f} ({100 * r['stages_ns'][name] / r['full_ns']:.0f} %)") + " |")
    lines.append("| rest (all stages off: loops, call, copies) | " + cells(lambda r: f"{r['rest_ns']:,.0f} ({100 * r['rest_ns'] / r['full_ns']:.0f} %)") + " |")
    lines.append("| *sum of the rows above* | " + cells(lambda r: f"{sum(r['stages_ns'].values()) + r['rest_ns']:,.0f}") + " |")
    lines.append("| **full kernel** (profiling build) | " + cells(lambda r: f"**{r['full_ns']:,.0f}**") + " |")
    lines.append("| full kernel (the package's cached build) | " + cells(lambda r: f"{r['production_kernel_ns']:,.0f}") + " |")
    lines.append("| Python face (`step()` minus the kernel) | " + cells(lambda r: f"{r['face_ns']:,.0f}") + " |")
    lines.append("| `step()`, kernel serial | " + cells(lambda r: f"{r['step_serial_ns']:,.0f} ({1e9 / r['step_serial_ns']:,.0f}/s)") + " |")
    lines.append(f"| `step()`, serial or `prange` on {res.get('threads', '?')} threads as tuned (wall clock) | "
                 + cells(lambda r: f"{r['step_tuned_ns']:,.0f} ({1e9 / r['step_tuned_ns']:,.0f}/s)") + " |")
    big = str(max(Es))
    if big in rows:
        r = rows[big]
        threads = res.get("threads") or 1
        budget = threads * 1e9 / TARGET_RATE
        top = sorted(r["stages_ns"].items(), key=lambda kv: -kv[1])[:2]
        lines += ["", f"Against the target of {TARGET_RATE:,.0f} env-steps/s at {big} environments on {threads} "
                      f"threads: at most {budget:,.0f} ns per env-step per thread; the full kernel takes "
                      f"{r['full_ns']:,.0f} ns ({r['full_ns'] / budget:.1f}x the budget) and `step()` "
                      f"{r['step_serial_ns']:,.0f} ns. The largest stages, {top[0][0]} ({top[0][1]:,.0f} ns) and "
                      f"{top[1][0]} ({top[1][1]:,.0f} ns), would not close the gap even if they cost nothing."
                      if r["full_ns"] - top[0][1] - top[1][1] > budget else
                      f"Against the target of {TARGET_RATE:,.0f} env-steps/s at {big} environments on {threads} "
                      f"threads: at most {budget:,.0f} ns per env-step per thread; the full kernel takes "
                      f"{r['full_ns']:,.0f} ns ({r['full_ns'] / budget:.1f}x the budget); the largest stages: "
                      f"{top[0][0]} ({top[0][1]:,.0f} ns), {top[1][0]} ({top[1][1]:,.0f} ns)."]
    return "\n".join(lines)


def run(seconds: float = 6.0, rounds: int = 3, batch_sizes=BATCH_SIZES) -> dict:
    """Measure in a fresh process (its own compiles; nothing written); returns the results with ``markdown``."""
    spec = json.dumps({"seconds": seconds, "rounds": rounds, "batch_sizes": list(batch_sizes)})
    load0 = os.getloadavg()[0]
    cp = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", spec], capture_output=True, text=True,
                        timeout=1800)
    if cp.returncode != 0:
        raise SystemExit(f"profile worker failed ({cp.returncode}): {cp.stderr.strip()[-2000:]}")
    res = json.loads(cp.stdout.strip().splitlines()[-1])
    res["loadavg"] = [load0, os.getloadavg()[0]]
    res["command"] = "python benchmarks/kernel_profile.py"
    res["markdown"] = table(res) + (
        f"\n\nStage costs by ablation (full build minus the build without the stage; subtractive, so they need not add "
        f"up), `{SCENARIO}`, 6 robots, random torques; load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after; "
        f"threading layer {res.get('threading_layer')}.")
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=6.0, help="measuring time per batch size (all builds, default 6)")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds (best of; default 3)")
    p.add_argument("--envs", default=",".join(map(str, BATCH_SIZES)), help="batch sizes (default 1,1024,4096)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the results to this JSON file")
    p.add_argument("--markdown", default=None, metavar="PATH", help="write the table to this markdown file")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        spec = json.loads(args.worker)
        print(json.dumps(_measure(spec["batch_sizes"], spec["seconds"], spec["rounds"])))
        return 0
    res = run(args.seconds, args.rounds, tuple(int(x) for x in args.envs.split(",")))
    print(res["markdown"])
    for path, text in ((args.json, None), (args.markdown, res["markdown"] + "\n")):
        if path:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            with open(path, "w") as fh:
                fh.write(text if text is not None else json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
