"""Generated documents: user commands never rewrite tracked files; blocks name their full command;
output paths create their folders; progress messages; the benchmark scripts' peers."""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys

import pytest

import rise_formation_env as rfe

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

import readme_block  # noqa: E402
import reference_controllers  # noqa: E402
import regenerate_docs  # noqa: E402
import throughput  # noqa: E402


def _read(*parts: str) -> str:
    with open(os.path.join(ROOT, *parts), encoding="utf-8") as fh:
        return fh.read()


def _sha(*parts: str) -> str:
    with open(os.path.join(ROOT, *parts), "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def test_readme_commands_never_rewrite_tracked_files():
    text = re.sub(r"<!-- (\w+):begin -->.*?<!-- \1:end -->", "", _read("README.md"), flags=re.S)
    shell = "\n".join(re.findall(r"```bash\n(.*?)```", text, re.S))
    assert "rise-formation reproduce --out reproduce_out" in shell
    assert "--readme" not in shell
    assert "docs/" not in shell and "benchmarks/results" not in shell
    assert "--report docs/reproduction.md" not in text  # not even as "the main job"


def test_maintainer_steps_are_documented_in_one_place():
    doc = _read("docs", "MAINTAINING.md")
    for cmd in regenerate_docs.commands(["all"]):
        shown = cmd.replace("python -m rise_formation_env.cli ", "rise-formation ")
        assert shown in doc, f"docs/MAINTAINING.md does not show {shown!r}"
    assert "python benchmarks/regenerate_docs.py" in doc
    with pytest.raises(SystemExit):
        regenerate_docs.commands(["nope"])


def _readme_with_block(tmp_path, name: str):
    p = tmp_path / "README.md"
    p.write_text(f"intro\n<!-- {name}:begin -->\nold\n<!-- {name}:end -->\nend\n", encoding="utf-8")
    return p


def test_block_header_names_command_version_and_commit(tmp_path):
    p = _readme_with_block(tmp_path, "x")
    readme_block.write_block(str(p), "x", "numbers", "python benchmarks/foo.py --budget 7")
    text = p.read_text()
    prov = rfe.provenance()
    assert "`python benchmarks/foo.py --budget 7`" in text and "numbers" in text and "old" not in text
    assert f"rise-formation-env {prov['version']} at commit {prov['commit']}" in text
    assert text.startswith("intro\n") and text.endswith("end\n")


def test_reference_controllers_json_in_new_folder_with_budget(tmp_path, capsys):
    tracked = _sha("benchmarks", "results", "reference_controllers.json")
    js = tmp_path / "a" / "b" / "rc.json"
    readme = _readme_with_block(tmp_path, "controllers")
    assert reference_controllers.main(["--max-cycles", "20", "--seeds", "2", "--json", str(js),
                                       "--readme", str(readme)]) == 0
    data = json.loads(js.read_text())
    assert data["provenance"] == rfe.provenance()
    assert "--max-cycles 20 --seeds 2" in data["command"] and data["command"] in readme.read_text()
    assert _sha("benchmarks", "results", "reference_controllers.json") == tracked


def _fake_run(spec, timeout):
    rate = 1000.0 * (1 + spec.get("num_envs", 1))
    return {"env_steps_per_s": rate, "agent_steps_per_s": 6 * rate, "env_steps_per_cpu_s": rate,
            "mem_bytes": 0, "threads": 1, "peer_version": "9.9", "env_module": "mpe2.simple_spread_v4",
            "ns_per_robot_step": 1.0}


def test_throughput_json_in_new_folder_with_budget_and_peers(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(throughput, "_run", _fake_run)
    js = tmp_path / "x" / "tp.json"
    readme = _readme_with_block(tmp_path, "throughput")
    assert throughput.main(["--quick", "--json", str(js), "--readme", str(readme)]) == 0
    data = json.loads(js.read_text())
    assert data["meta"]["provenance"] == rfe.provenance()
    assert data["meta"]["command"] == "python benchmarks/throughput.py --quick --seconds 0.5"
    assert set(data["vmas"]) == {"1", "32"} and data["scaling"] == []
    assert "mpe2 9.9 simple_spread_v4" in readme.read_text()


def test_latest_peer_env_version_is_detected():
    names = ["simple_v3", "simple_spread_v3", "simple_spread_v4", "simple_spread_v10x", "_mpe_utils"]
    assert throughput.latest_env_module("mpe2", "simple_spread", names) == "mpe2.simple_spread_v4"
    assert throughput.latest_env_module("mpe2", "simple_spread", ["simple_spread_v3"]) == "mpe2.simple_spread_v3"
    with pytest.raises(ImportError, match="simple_spread_v<N>"):
        throughput.latest_env_module("mpe2", "simple_spread", ["simple_v3"])


def test_installed_mpe2_provides_a_simple_spread():
    pytest.importorskip("mpe2")
    import importlib

    mod = importlib.import_module(throughput.latest_env_module("mpe2", "simple_spread"))
    env = mod.parallel_env(N=6, continuous_actions=True, max_cycles=3)
    env.reset(seed=0)
    assert len(env.agents) == 6


def test_evaluate_sb3_json_in_new_folder_with_provenance(tmp_path, capsys):
    pytest.importorskip("torch")
    from baselines import evaluate_sb3

    js = tmp_path / "eval" / "deep" / "e.json"
    out = evaluate_sb3.main([os.path.join(ROOT, "baselines", "models", "bc"), "--seeds", "100", "--max-cycles", "20",
                             "--json", str(js)])
    saved = json.loads(js.read_text())
    assert saved["provenance"] == rfe.provenance() == out["provenance"]
    assert saved["seeds"] == [100]
    err = capsys.readouterr().err   # never silent while loading and running: progress on stderr
    assert "evaluate_sb3: loading" in err and "evaluate_sb3: bc on rl_followers, seeds 100" in err
    assert "100.0 %" in err


def test_compile_messages_and_time_estimate():
    numba = pytest.importorskip("numba")
    from rise_formation_env.sim.numba_cache import reporting_compilation
    from rise_formation_env.report.reproduce import eta_text

    said: list[str] = []

    @numba.njit
    def inc(x):
        return x + 1

    with reporting_compilation(said.append) as rec:
        assert inc(1) == 2
        assert inc(2) == 3            # compiled already: no message
    assert len(said) == 2 and said[0].startswith("compiling numba kernels") and said[1].startswith("compiled in")
    assert rec.count == 1 and rec.seconds > 0
    assert eta_text(10.0, 0.0, 100.0) == "estimating the time left"
    assert eta_text(10.0, 25.0, 100.0) == "about 30 s left"
    assert eta_text(10.0, 100.0, 100.0) == "about 0 s left"


def _pool_events(costs, early, workers, rate=2000.0, overhead=0.6, jitter=0.15, seed=0):
    """A synthetic process pool running ``costs`` longest first (the reproduction's order); run i
    ends after 1 % of its work if ``early[i]`` (a divergence). Finish events ``(t, cost, work, wall)``."""
    import heapq
    import random

    rng = random.Random(seed)
    free = [0.0] * workers
    ev = []
    for i in sorted(range(len(costs)), key=lambda i: -costs[i]):
        start = heapq.heappop(free)
        work = costs[i] * (0.01 if early[i] else 1.0)
        wall = overhead + work / rate * (1 + rng.uniform(-jitter, jitter))
        ev.append((start + wall, costs[i], work, wall))
        heapq.heappush(free, start + wall)
    return sorted(ev)


@pytest.mark.parametrize("workers", [1, 2, 4])
def test_time_left_is_stable_on_synthetic_timings(workers):
    """The reproduction's estimate (reproduction_plan.TimeLeft) on a plan whose longest runs diverge
    first (as the printed laws do): no estimate before a substantial run finished, then within
    [0.7, 1.5] x the true time left (+ 10 s), falling with the clock, never jumping up."""
    from rise_formation_env.report.reproduction_plan import TimeLeft, eta_text

    costs = [44000.0] * 10 + [22000.0] * 12 + [9000.0] * 8 + [5000.0] * 6
    early = [i % 3 == 0 for i in range(10)] + [i % 4 == 0 for i in range(12)] + [False] * 8 + [True, False] * 3
    ev = _pool_events(costs, early, workers)
    end = ev[-1][0]
    est, k, t, prev, done, left_cost, old = TimeLeft(costs, workers), 0, 0.0, None, 0.0, sum(costs), []
    while t < end:
        while k < len(ev) and ev[k][0] <= t:
            at, c, w, wall = ev[k]
            est.finished(c, w, wall, at)
            done, left_cost, k = done + w, left_cost - c, k + 1
        left, true = est.seconds_left(t), end - t
        substantial = any(e[2] >= 0.25 * e[1] for e in ev[:k])
        assert (left is None) == (not substantial), (t, left)
        assert (est.text(t) == "estimating the time left") == (left is None)
        if left is not None:
            assert 0.7 * true - 10.0 <= left <= 1.5 * true + 10.0, (workers, t, left, true)
            if prev is not None:
                assert left <= prev * 1.1 + 2.0, (workers, t, prev, left)  # falls, never jumps up
            prev = left
        old.append(eta_text(t, done, done + left_cost))
        t += 5.0
    # the same timings through the plain extrapolation of the earlier estimate: the jumps users saw
    olds = [float(x.split()[1]) for x in old if x.startswith("about")]
    assert max(olds) > 10 * min(olds)
    for at, c, w, wall in ev[k:]:
        est.finished(c, w, wall, at)
    assert est.unfinished == 0 and est.seconds_left(end) == 0.0 and est.text(end) == "about 0 s left"


def test_versions_kept_fails_on_an_unannounced_downgrade(tmp_path, capsys):
    """.ci/versions_kept.py (run in .ci/run after every extra's install): a distribution now older
    than in the snapshot, or gone, fails the check unless announced with --allow."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("versions_kept", os.path.join(ROOT, ".ci", "versions_kept.py"))
    vk = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(vk)
    now = vk.installed()
    assert now["numpy"] == __import__("numpy").__version__
    assert vk.changes({"a": "1.0", "b": "2.0", "c": "1.0"}, {"a": "1.0.1", "b": "1.9"}) == [("b", "2.0", "1.9"),
                                                                                              ("c", "1.0", None)]
    snap = tmp_path / "before.json"
    assert vk.main(["snapshot", str(snap)]) == 0
    assert vk.main(["check", str(snap)]) == 0
    before = json.loads(snap.read_text())
    before["numpy"], before["not-a-real-dist"] = "999.0", "1.0"     # as if numpy went back and a dist vanished
    snap.write_text(json.dumps(before))
    capsys.readouterr()
    assert vk.main(["check", str(snap), "--what", "the x extra"]) == 1
    err = capsys.readouterr().err
    assert "the x extra downgraded" in err and "numpy 999.0 -> " in err and "not-a-real-dist 1.0 -> removed" in err
    assert vk.main(["check", str(snap), "--allow", "numpy=why", "--allow", "not_a_real_dist"]) == 0
    assert "announced: why" in capsys.readouterr().out
