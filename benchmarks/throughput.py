"""Throughput of rise-formation-env beside its peers, on this machine, in one invocation.

Runs every configuration in its own subprocess (so that peak memory is that
configuration's own: RSS high-water mark minus the RSS after imports and a
small warm-up run, which also loads or compiles the numba kernels), and prints
a table of env-steps/s, agent-steps/s, peak memory and the ratios ours/peer.

Ours (rise-formation-env):
  * ``parallel``: the PettingZoo ParallelEnv, paper wedge (6 robots), torque
    actions, obstacles on (``paper_scenario2``: 4 circles, 2 moving, robots
    sense each other), noise and disturbances on, one RK4 physics step of
    1 ms per env step, random torques uniform over the action space (a
    pre-drawn pool of 64, cycled; the peers get the same treatment), finished
    episodes reset;
  * ``batched``: ``rise_formation_env.envs.vector`` with the same scenario at
    1, 32, 1024 and 4096 environments (numba kernel, ``prange`` over the
    environments on all cores from 64 environments; also 4096 on one thread).

Peers (``pip install "rise-formation-env[bench]"`` = mpe2, vmas, pinned in
``pyproject.toml`` to the releases this script was run against):
  * PettingZoo MPE2 ``simple_spread``, 6 agents, continuous actions, in the
    newest version the installed MPE2 ships (``simple_spread_v4`` in MPE2 1.2,
    ``simple_spread_v3`` in 1.1; :func:`latest_env_module`);
  * VMAS on the CPU, 6 ``DiffDrive`` agents and 2 circle obstacles (the small
    scenario below), ``torch.set_num_threads(1)``, same batch sizes.

**The steps are not the same work.** Ours: torque-level dynamics (3) with
friction, disturbances and sensor noise, RK4 at dt = 1 ms, formation geometry,
nearest-obstacle sensing and named reward terms. MPE2: holonomic point masses,
Euler at dt = 0.1 s. VMAS: DiffDrive (kinematic unicycle, RK4) plus VMAS's
collision physics at dt = 0.1 s. One of our steps covers 1 ms of simulated
time, one of theirs 100 ms.

A robots-per-environment scaling measurement (6 -> 200 robots per env, wedge
formation, same obstacles) reports the cost per robot-step of the batched env.

Usage::

    python benchmarks/throughput.py               # full run (a few minutes)
    python benchmarks/throughput.py --quick       # about a minute: 0.5 s each, 1 and 32 envs, no scaling
    python benchmarks/throughput.py --json out/throughput.json
    python benchmarks/throughput.py --profile-only  # where the kernel's time goes, per stage (a minute or two)
    python benchmarks/throughput.py --profile       # the full run, then the stage profile

Against an earlier commit, side by side in the same run (a shared machine's
load drifts; only ratios measured this way mean anything)::

    python benchmarks/throughput.py --against HEAD~1 --no-peers --no-scaling
    python benchmarks/throughput.py --against HEAD~1 --compile   # also the cold numba compile time

``--against REV`` extracts ``rise_formation_env/`` of ``REV`` (``git archive``,
into a temporary folder; nothing in the repository is touched) and runs every
"ours" configuration with that package right after the current one, each in its
own process (the earlier package gets its own temporary numba cache); the table
gains a column ``now/REV``. ``--compile`` measures the cold compile (empty
numba cache) of the env kernel and one policy variant (``nn_rise/stabilised``
acting on 64 environments), then the same again from the warm cache.

Nothing is written unless ``--json`` is given (missing folders are created);
``--readme`` (the README's block) is for the maintainer step of
``docs/MAINTAINING.md`` only.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import re
import subprocess
import sys
import time

BATCH_SIZES = (1, 32, 1024, 4096)
QUICK_BATCH_SIZES = (1, 32)
SCALING_ROBOTS = (6, 12, 25, 50, 100, 200)
SCENARIO = "paper_scenario2"
N_AGENTS = 6
POOL = 64  # pre-drawn random action batches, cycled (drawn before the memory baseline)


# ---------------------------------------------------------------------------
# Worker side (one configuration per process)
# ---------------------------------------------------------------------------


def _rss_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def _peak_rss_bytes() -> int:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


ROUNDS = 3


def _timed(step, seconds: float, min_steps: int) -> tuple[int, float, float]:
    """Call ``step()`` for ``ROUNDS`` rounds of ``seconds / ROUNDS`` each (at least
    ``min_steps`` calls per round); return the best round's ``(steps, wall s, CPU s)``
    (best of rounds: other processes on a shared machine only ever slow a round down)."""
    best = None
    for _ in range(ROUNDS):
        n = 0
        t0, c0 = time.perf_counter(), time.process_time()
        deadline = t0 + seconds / ROUNDS
        while True:
            for _ in range(min_steps):
                step()
            n += min_steps
            t = time.perf_counter()
            if t >= deadline:
                break
        r = (n, t - t0, time.process_time() - c0)
        if best is None or r[0] / r[1] > best[0] / best[1]:
            best = r
    return best


def _vector_module():
    """``rise_formation_env.envs.vector``, or the flat ``rise_formation_env.vector`` of a revision from
    before the subpackages (``--against REV``)."""
    try:
        return importlib.import_module("rise_formation_env.envs.vector")
    except ImportError:
        return importlib.import_module("rise_formation_env" + ".vector")


def _parallel_rate(make, seconds: float, warm_steps: int) -> dict:
    """Steps/s of a PettingZoo ParallelEnv made by ``make()`` (the ours and mpe2 rows): a warm-up env
    first (numba kernels loaded or compiled), then random actions uniform over each agent's action space
    from a pre-drawn pool of ``POOL`` (cycled), finished episodes reset, ``warm_steps`` untimed steps."""
    import numpy as np

    w = make()
    w.reset(seed=0)
    w.step({a: np.zeros(w.action_space(a).shape, np.float32) for a in w.agents})
    rng = np.random.default_rng(0)
    sp = w.action_space(w.possible_agents[0])
    pool = [{a: rng.uniform(sp.low, sp.high).astype(np.float32) for a in w.possible_agents} for _ in range(POOL)]
    base = _rss_bytes()
    env = make()
    env.reset(seed=0)
    k = [0]

    def step():
        env.step(pool[k[0] % POOL])
        k[0] += 1
        if not env.agents:
            env.reset()

    for _ in range(warm_steps):
        step()
    n, dt, cpu = _timed(step, seconds, warm_steps)
    return dict(steps=n, seconds=dt, cpu_seconds=cpu, num_envs=1, agents=len(env.possible_agents), rss_base=base)


def _ours_parallel(seconds: float, **_):
    import rise_formation_env as rfe

    return _parallel_rate(lambda: rfe.parallel_env(SCENARIO), seconds, 200)


def _ours_batched(seconds: float, num_envs: int, threads: int | None = None, n_robots: int = 6, **_):
    import numpy as np

    if threads is not None:
        import numba

        numba.set_num_threads(threads)
    vector = _vector_module()

    over = {} if n_robots == 6 else {"formation.n_followers": n_robots - 1}
    w = vector.make(SCENARIO, max(num_envs, 64) if num_envs >= 64 else num_envs, **over)  # warm-up, same kernels
    w.reset(seed=0)
    w.step(np.zeros((w.num_envs, w.n_agents, 2), np.float32))
    rng = np.random.default_rng(0)
    hi = w.single_action_space.high
    pool = [rng.uniform(-hi, hi, (num_envs, w.n_agents, 2)).astype(np.float32) for _ in range(POOL)]
    del w
    base = _rss_bytes()
    venv = vector.make(SCENARIO, num_envs, **over)
    venv.reset(seed=0)
    k = [0]

    def step():
        venv.step(pool[k[0] % POOL])
        k[0] += 1

    for _ in range(5):
        step()
    per_call = max(1, int(2000 // max(1, num_envs)))
    n, dt, cpu = _timed(step, seconds, per_call)
    import numba

    return dict(steps=n * num_envs, seconds=dt, cpu_seconds=cpu, num_envs=num_envs, agents=venv.n_agents, rss_base=base,
                robots=venv.core.n_robots, threads=numba.get_num_threads(), backend=venv.backend)


def _compile(seconds: float, **_):
    """Cold numba compile of the env kernel (serial and prange) plus one policy variant, in this process's
    (empty) ``$NUMBA_CACHE_DIR``; ``steps``/``seconds`` = 1 / wall time of the whole warm-up."""
    import numpy as np

    t0, c0 = time.perf_counter(), time.process_time()
    from rise_formation_env import controllers
    vector = _vector_module()

    venv = vector.make(SCENARIO, 64)
    obs, _ = venv.reset(seed=0)
    pol = controllers.make("nn_rise", venv, variant="stabilised")
    pol.reset_batch(np.ones(64, dtype=bool), list(range(64)), num_envs=64)
    for _ in range(8):  # both kernel variants (the tuner alternates) and the policy kernel
        obs, *_ = venv.step(pol.act_batch(obs))
    dt = time.perf_counter() - t0
    return dict(steps=1, seconds=dt, cpu_seconds=time.process_time() - c0, num_envs=64, agents=venv.n_agents,
                rss_base=0)


def latest_env_module(package: str, base: str, names: list[str] | None = None) -> str:
    """Name of the newest ``<base>_v<N>`` module of ``package`` (``names``: its module names, for tests).

    PettingZoo-style packages bump the suffix when an environment changes
    (MPE2 1.1 ships ``simple_spread_v3``, 1.2 ``simple_spread_v4``).
    """
    if names is None:
        import pkgutil

        names = [m.name for m in pkgutil.iter_modules(importlib.import_module(package).__path__)]
    found = [(int(m.group(1)), n) for n in names if (m := re.fullmatch(rf"{re.escape(base)}_v(\d+)", n))]
    if not found:
        raise ImportError(f"{package} has no {base}_v<N> module (found: {', '.join(sorted(names)) or 'none'})")
    return f"{package}.{max(found)[1]}"


def _version(dist: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def _mpe2(seconds: float, **_):
    name = latest_env_module("mpe2", "simple_spread")
    simple_spread = importlib.import_module(name)
    res = _parallel_rate(lambda: simple_spread.parallel_env(N=N_AGENTS, continuous_actions=True, max_cycles=25),
                         seconds, 50)
    return dict(res, env_module=name, peer_version=_version("mpe2"))


def _vmas_scenario():
    import torch
    from vmas.simulator.core import Agent, Landmark, Sphere, World
    from vmas.simulator.dynamics.diff_drive import DiffDrive
    from vmas.simulator.scenario import BaseScenario

    class SixDiffDriveTwoObstacles(BaseScenario):
        """6 DiffDrive agents and 2 circle obstacles; reward: minus the distance to the origin."""

        def make_world(self, batch_dim, device, **kwargs):
            world = World(batch_dim, device)  # dt = 0.1 s, 1 substep
            for i in range(N_AGENTS):
                world.add_agent(Agent(name=f"agent_{i}", collide=True, shape=Sphere(0.1),
                                      u_range=[1.0, 1.0], u_multiplier=[1.0, 1.0],
                                      dynamics=DiffDrive(world, integration="rk4")))
            for i in range(2):
                world.add_landmark(Landmark(name=f"obstacle_{i}", collide=True, movable=False, shape=Sphere(0.3)))
            return world

        def reset_world_at(self, env_index=None):
            for i, agent in enumerate(self.world.agents):
                pos = torch.tensor([-1.5 + 0.6 * i, -1.0], device=self.world.device)
                agent.set_pos(pos if env_index is not None else pos.expand(self.world.batch_dim, 2),
                              batch_index=env_index)
                rot = torch.zeros(1, device=self.world.device)
                agent.set_rot(rot if env_index is not None else rot.expand(self.world.batch_dim, 1),
                              batch_index=env_index)
            for i, lm in enumerate(self.world.landmarks):
                pos = torch.tensor([-0.6 + 1.2 * i, 0.5], device=self.world.device)
                lm.set_pos(pos if env_index is not None else pos.expand(self.world.batch_dim, 2),
                           batch_index=env_index)

        def observation(self, agent):
            rel = [lm.state.pos - agent.state.pos for lm in self.world.landmarks]
            return torch.cat([agent.state.pos, agent.state.vel, agent.state.rot] + rel, dim=-1)

        def reward(self, agent):
            return -torch.linalg.vector_norm(agent.state.pos, dim=-1)

    return SixDiffDriveTwoObstacles


def _vmas(seconds: float, num_envs: int, **_):
    import torch

    torch.set_num_threads(1)
    import vmas

    Scn = _vmas_scenario()

    def make(n):
        return vmas.make_env(Scn(), num_envs=n, device="cpu", continuous_actions=True, seed=0)

    w = make(num_envs)
    w.reset()
    w.step([torch.zeros(num_envs, 2) for _ in w.agents])
    del w
    g = torch.Generator().manual_seed(0)
    pool = [[torch.rand(num_envs, 2, generator=g) * 2 - 1 for _ in range(N_AGENTS)] for _ in range(POOL)]
    base = _rss_bytes()
    env = make(num_envs)
    env.reset()
    k = [0]

    def step():
        env.step(pool[k[0] % POOL])
        k[0] += 1

    for _ in range(3):
        step()
    per_call = max(1, int(200 // max(1, num_envs)))
    n, dt, cpu = _timed(step, seconds, per_call)
    return dict(steps=n * num_envs, seconds=dt, cpu_seconds=cpu, num_envs=num_envs, agents=N_AGENTS, rss_base=base,
                threads=torch.get_num_threads(), peer_version=_version("vmas"))


WORKERS = {"ours_parallel": _ours_parallel, "ours_batched": _ours_batched, "mpe2": _mpe2, "vmas": _vmas,
           "compile": _compile}


def _worker(spec: dict) -> dict:
    fn = WORKERS[spec["kind"]]
    out = fn(**spec)
    out["peak_rss"] = _peak_rss_bytes()
    out["mem_bytes"] = max(0, out["peak_rss"] - out.pop("rss_base"))
    out["env_steps_per_s"] = out["steps"] / out["seconds"]
    out["env_steps_per_cpu_s"] = out["steps"] / max(out["cpu_seconds"], 1e-9)
    out["agent_steps_per_s"] = out["env_steps_per_s"] * out["agents"]
    import rise_formation_env

    out["package"] = os.path.dirname(rise_formation_env.__file__)
    if "robots" in out:
        out["ns_per_robot_step"] = 1e9 / (out["env_steps_per_s"] * out["robots"])
    return out


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------


def _run(spec: dict, timeout: float) -> dict:
    """One configuration in its own process; ``spec["tree"]``: import the package from that folder
    (``spec["cache"]``: its numba cache folder)."""
    spec = dict(spec)
    tree, cache = spec.pop("tree", None), spec.pop("cache", None)
    env = dict(os.environ)
    if tree:
        env["PYTHONPATH"] = tree + os.pathsep + env.get("PYTHONPATH", "")
    if cache:
        env["NUMBA_CACHE_DIR"] = cache
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(spec)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout:.0f} s"}
    if p.returncode != 0:
        lines = (p.stderr or p.stdout).strip().splitlines()
        return {"error": lines[-1] if lines else f"exit code {p.returncode}"}
    return json.loads(p.stdout.strip().splitlines()[-1])


def _extract_revision(rev: str, dest: str) -> str:
    """``rise_formation_env/`` of git revision ``rev`` extracted into ``dest/tree`` (``git archive``); the folder."""
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    tree = os.path.join(dest, "tree")
    os.makedirs(tree)
    arch = subprocess.run(["git", "-C", repo, "archive", "--format=tar", rev, "rise_formation_env"],
                          capture_output=True, check=False)
    if arch.returncode != 0:
        raise SystemExit(f"--against: git archive {rev!r} failed: {arch.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", tree], input=arch.stdout, check=True)
    return tree


def _fmt_rate(x) -> str:
    return "-" if x is None else f"{x:,.0f}"


def _fmt_mem(b) -> str:
    return "-" if b is None else f"{b / 2**20:,.1f} MiB"


#: the throughput targets: (row, at least env-steps/s, at least this ratio against the peer or None, peer)
TARGETS = (("parallel", 45_000, 35.0, "mpe2"), ("batched_1024", 1_000_000, None, "vmas"),
           ("batched_4096", 2_000_000, 4.0, "vmas"))


def _target_lines(res: dict, big: int, ratio) -> list[dict]:
    """Met / missed, per target of :data:`TARGETS`, with the measured numbers (rows that ran only)."""
    out = []
    for key, rate, times, peer in TARGETS:
        r = res["ours"].get(key)
        if not r or "error" in r:
            continue
        p = res["mpe2"] if peer == "mpe2" else res["vmas"].get(key.split("_")[-1])
        rat = ratio(r, p)
        ok_rate = r["env_steps_per_s"] >= rate
        text = (f"{key}: {_fmt_rate(r['env_steps_per_s'])} env-steps/s (target >= {rate:,}: "
                f"{'met' if ok_rate else 'missed'})")
        if rat is not None and times is not None:
            text += f", {rat:.1f}x {peer} (target >= {times:g}x: {'met' if rat >= times else 'missed'})"
        out.append({"row": key, "env_steps_per_s": r["env_steps_per_s"], "ratio": rat, "rate_met": ok_rate,
                    "ratio_met": None if rat is None or times is None else rat >= times, "text": text})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true",
                   help="short run: 0.5 s per configuration, batches of 1 and 32 envs, no scaling measurement")
    p.add_argument("--seconds", type=float, default=None, help="measuring time per configuration (default 3, quick 0.5)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the results to this JSON file")
    p.add_argument("--no-peers", action="store_true", help="skip mpe2 and VMAS")
    p.add_argument("--no-scaling", action="store_true", help="skip the robots-per-env scaling measurement")
    p.add_argument("--readme", default=None, metavar="PATH",
                   help="maintainers: also write the table into this README's throughput block")
    p.add_argument("--against", default=None, metavar="REV",
                   help="also measure every 'ours' row with the package of git revision REV, side by side")
    p.add_argument("--compile", action="store_true",
                   help="also measure the cold numba compile (env kernel + one policy variant) and the cached load")
    p.add_argument("--envs", default=None, metavar="E1,E2",
                   help="batch sizes of the batched rows (default 1,32,1024,4096; quick 1,32)")
    p.add_argument("--only-batched", action="store_true", help="only the batched rows (no ParallelEnv, no peers)")
    p.add_argument("--profile", action="store_true",
                   help="also break the batched kernel's time per env-step into its stages at 1, 1024 and 4096 "
                        "envs (stage-ablated builds; benchmarks/kernel_profile.py)")
    p.add_argument("--profile-only", action="store_true", help="only the stage profile (implies --profile)")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker is not None:
        print(json.dumps(_worker(json.loads(args.worker))))
        return 0
    if args.readme and (args.against or args.only_batched or args.profile_only):
        p.error("--readme: only from a plain full run (no --against / --only-batched / --profile-only)")
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    if args.profile_only:
        import kernel_profile

        prof = kernel_profile.run(seconds=args.seconds if args.seconds is not None else 6.0)
        print(prof["markdown"])
        if args.json:
            from readme_block import write_json

            write_json(args.json, {"profile": prof})
        return 0

    seconds = args.seconds if args.seconds is not None else (0.5 if args.quick else 3.0)
    batch_sizes = QUICK_BATCH_SIZES if args.quick else BATCH_SIZES
    if args.envs:
        batch_sizes = tuple(int(x) for x in args.envs.split(","))
    scaling = not (args.no_scaling or args.quick)
    big = batch_sizes[-1]
    command = ("python benchmarks/throughput.py" + (" --quick" if args.quick else "") + f" --seconds {seconds:g}"
               + (" --no-peers" if args.no_peers else "") + (" --no-scaling" if args.no_scaling else "")
               + (" --profile" if args.profile else ""))
    timeout = 600.0
    rows: list[tuple[str, dict, dict]] = []
    import tempfile

    tmp = tempfile.TemporaryDirectory(prefix="rfe-throughput-")
    prev_tree = _extract_revision(args.against, tmp.name) if args.against else None
    prev: dict[str, dict] = {}

    def run(label, spec, key=None):
        spec = dict(spec, seconds=seconds)
        print(f"  running {label} ...", file=sys.stderr, flush=True)
        r = _run(spec, timeout)
        rows.append((label, spec, r))
        if prev_tree is not None and key is not None:  # the same configuration with REV's package, right after
            print(f"  running {label} @ {args.against} ...", file=sys.stderr, flush=True)
            prev[key] = _run(dict(spec, tree=prev_tree, cache=os.path.join(tmp.name, "numba")), timeout)
        return r

    load0 = os.getloadavg()[0]
    print(f"rise-formation-env throughput on {platform.node()} ({os.cpu_count()} CPUs, {platform.processor() or platform.machine()}),"
          f" load average before: {load0:.2f}", file=sys.stderr)
    res = {"ours": {}, "mpe2": None, "vmas": {}, "scaling": []}
    # ours and the peer at the same batch size back to back (a shared machine drifts)
    peers = not (args.no_peers or args.only_batched)
    if args.compile:
        res["compile"] = {}
        for which, tree in (("now", None), (args.against, prev_tree)):
            if which is None:
                continue
            cache = tempfile.mkdtemp(prefix="numba-cold-", dir=tmp.name)
            spec = {"kind": "compile", "tree": tree, "cache": cache}
            print(f"  compiling cold ({which}) ...", file=sys.stderr, flush=True)
            cold = _run(dict(spec, seconds=0), timeout)
            warm = _run(dict(spec, seconds=0), timeout)
            res["compile"][which] = {"cold_s": cold.get("seconds"), "cached_s": warm.get("seconds"),
                                     "error": cold.get("error") or warm.get("error")}
    if not args.only_batched:
        res["ours"]["parallel"] = run("ours ParallelEnv", {"kind": "ours_parallel"}, "parallel")
    else:
        res["ours"]["parallel"] = None
    if peers:
        res["mpe2"] = run("mpe2 simple_spread", {"kind": "mpe2"})
    for E in batch_sizes:
        res["ours"][f"batched_{E}"] = run(f"ours batched {E}", {"kind": "ours_batched", "num_envs": E}, f"batched_{E}")
        if peers:
            res["vmas"][str(E)] = run(f"vmas {E}", {"kind": "vmas", "num_envs": E})
    res["ours"][f"batched_{big}_1thread"] = run(f"ours batched {big}, 1 thread",
                                                {"kind": "ours_batched", "num_envs": big, "threads": 1},
                                                f"batched_{big}_1thread")
    if scaling:
        for n in SCALING_ROBOTS:
            E = max(8, int(round(24576 / n)))
            r = run(f"scaling {n} robots x {E} envs", {"kind": "ours_batched", "num_envs": E, "n_robots": n},
                    f"scaling_{n}")
            res["scaling"].append({"robots": n, "num_envs": E, **r})

    # -- table
    def ratio(a, b):
        if not a or not b or "error" in a or "error" in b:
            return None
        return a["env_steps_per_s"] / b["env_steps_per_s"]

    lines = []
    hdr = (f"{'configuration':36s} {'envs':>5s} {'env-steps/s':>14s} {'agent-steps/s':>14s} {'per CPU-s':>12s} "
           f"{'peak mem':>12s} {'ours/peer':>16s}")
    lines += [hdr, "-" * len(hdr)]

    def line(label, r, num_envs, rat=None, peer=""):
        if r is None:
            return
        if "error" in r:
            lines.append(f"{label:36s} {num_envs:>5} {'error: ' + r['error'][:60]}")
            return
        rs = "" if rat is None else f"{rat:,.1f}x {peer}"
        lines.append(f"{label:36s} {num_envs:>5} {_fmt_rate(r['env_steps_per_s']):>14s} "
                     f"{_fmt_rate(r['agent_steps_per_s']):>14s} {_fmt_rate(r['env_steps_per_cpu_s']):>12s} "
                     f"{_fmt_mem(r['mem_bytes']):>12s} {rs:>16s}")

    line("ours ParallelEnv (6 robots)", res["ours"]["parallel"], 1, ratio(res["ours"]["parallel"], res["mpe2"]), "vs mpe2")
    for E in batch_sizes:
        r = res["ours"][f"batched_{E}"]
        th = f", {r.get('threads', '?')} thr" if "error" not in r else ""
        line(f"ours batched{th}", r, E, ratio(r, res["vmas"].get(str(E))), "vs vmas")
    r = res["ours"][f"batched_{big}_1thread"]
    line("ours batched, 1 thread", r, big, ratio(r, res["vmas"].get(str(big))), "vs vmas")
    if res["mpe2"] is not None:
        m = res["mpe2"]
        line(f"mpe2 {m.get('peer_version', '?')} {m.get('env_module', 'simple_spread').split('.')[-1]}, 6 ag.", m, 1)
    for E in batch_sizes:
        if str(E) in res["vmas"]:
            line(f"vmas {res['vmas'][str(E)].get('peer_version', '?')} 6 DiffDrive + 2 obst.", res["vmas"][str(E)], E)
    targets = _target_lines(res, big, ratio)
    if targets:
        res["targets"] = targets
        lines += ["", "throughput targets, from the rows above:"] + [f"  {t['text']}" for t in targets]
    if res["scaling"]:
        lines += ["", f"{'robots/env':>10s} {'envs':>6s} {'env-steps/s':>14s} {'ns per robot-step':>18s} {'vs 6 robots':>12s}"]
        base = next((s["ns_per_robot_step"] for s in res["scaling"] if "error" not in s), None)
        for s in res["scaling"]:
            if "error" in s:
                lines.append(f"{s['robots']:>10} {s['num_envs']:>6} error: {s['error'][:60]}")
                continue
            lines.append(f"{s['robots']:>10} {s['num_envs']:>6} {_fmt_rate(s['env_steps_per_s']):>14s} "
                         f"{s['ns_per_robot_step']:>18.1f} {s['ns_per_robot_step'] / base:>11.2f}x")
    if prev:
        lines += ["", f"against {args.against} (its package from git, measured right after each row above):",
                  f"{'configuration':36s} {'env-steps/s now':>16s} {'@ ' + args.against:>16s} {'now/REV':>8s}"]
        for key, rp in prev.items():
            rn = res["ours"].get(key) or next((s for s in res["scaling"] if f"scaling_{s['robots']}" == key), None)
            rat = ratio(rn, rp)
            lines.append(f"{key:36s} {_fmt_rate((rn or {}).get('env_steps_per_s')):>16s} "
                         f"{_fmt_rate(rp.get('env_steps_per_s')):>16s} "
                         f"{'-' if rat is None else f'{rat:.3f}':>8s}")
        res["against"] = {"rev": args.against, "rows": prev,
                          "ratios": {k: ratio(res["ours"].get(k), v) for k, v in prev.items()}}
    if res.get("compile"):
        lines += ["", "cold numba compile (env kernel + nn_rise/stabilised policy, empty cache) / from the cache:"]
        for which, c in res["compile"].items():
            if c["error"]:
                lines.append(f"  {which}: error: {c['error'][:80]}")
            else:
                lines.append(f"  {which}: cold {c['cold_s']:.1f} s, cached {c['cached_s']:.1f} s")
    note = ("Peers do different work per step: MPE2 holonomic point masses and VMAS kinematic DiffDrive, both at "
            "dt = 0.1 s; ours: torque-level dynamics with friction, disturbances and sensor noise, RK4 at dt = 1 ms, "
            "obstacle and robot sensing. Peak memory: RSS high-water mark of the configuration's own process minus "
            "its RSS after imports and warm-up.")
    lines += ["", note,
              "env-steps/s: wall clock, best of 3 rounds; per CPU-s: env-steps per second of CPU time of the process "
              "(all its threads), steadier when other processes share the machine.",
              f"load average before: {load0:.2f}, after: {os.getloadavg()[0]:.2f} (other processes skew wall-clock rates)"]
    print("\n".join(lines))
    if args.profile:
        import kernel_profile

        print("  profiling the kernel's stages ...", file=sys.stderr, flush=True)
        res["profile"] = kernel_profile.run(seconds=max(2.0, 2 * seconds))
        print("\n" + res["profile"]["markdown"])
    from rise_formation_env import provenance

    res["meta"] = dict(machine=platform.node(), cpus=os.cpu_count(), python=platform.python_version(),
                       command=command, provenance=provenance(),
                       peers={"mpe2": _version("mpe2"), "vmas": _version("vmas")},
                       seconds_per_config=seconds, scenario=SCENARIO, note=note,
                       loadavg_start=load0, loadavg_end=os.getloadavg()[0], time=time.strftime("%Y-%m-%d %H:%M:%S"))
    res["ratios"] = {
        "parallel_vs_mpe2": ratio(res["ours"]["parallel"], res["mpe2"]),
        **{f"batched_{E}_vs_vmas": ratio(res["ours"][f"batched_{E}"], res["vmas"].get(str(E))) for E in batch_sizes},
    }
    from readme_block import block_header, replace_block, write_json

    if args.json:
        write_json(args.json, res)
        print(f"wrote {args.json}", file=sys.stderr)
    if args.readme:

        body = f"{block_header(command)}\n\n```text\n" + "\n".join(lines).rstrip() + "\n```"
        if res.get("profile"):
            body += ("\n\nWhere the batched kernel's time goes (stage-ablated builds of the same kernel, "
                     "`benchmarks/kernel_profile.py`):\n\n" + res["profile"]["markdown"])
        replace_block(args.readme, "throughput", body)
        print(f"updated {args.readme}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
