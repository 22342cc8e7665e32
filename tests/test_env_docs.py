"""The environment's documentation, version id and Gymnasium registration."""

from __future__ import annotations

import contextlib
import importlib
import inspect
import io
import pydoc
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.sim.core import OBSERVATION_FIELDS

gym = pytest.importorskip("gymnasium")

SECTIONS = ("Description", "Agents", "Action Space", "Observation Space", "Rewards", "Starting State",
            "Episode End", "Arguments", "Example", "Version History")


def _help_text(obj) -> str:
    return pydoc.render_doc(obj, renderer=pydoc.plaintext)


@pytest.mark.parametrize("factory", ["parallel_env", "env", "raw_env"])
def test_help_of_every_factory_is_the_full_documentation(factory):
    text = _help_text(getattr(rfe, factory))
    for sec in SECTIONS:
        assert f"## {sec}" in text, f"help({factory}) lacks the {sec!r} section"
    for name, _, unit, _ in OBSERVATION_FIELDS:  # every observation field is in the table
        assert re.search(rf"\b{name}\b", text), name
    for word in ("Termination", "Truncation", "rise_formation_v0", "RiseFormation-SingleFollower-v0"):
        assert word in text
    assert len(text.splitlines()) > 100


def test_observation_table_units_match_the_layout():
    doc = inspect.cleandoc(rfe.FormationParallelEnv.__doc__)
    rows = {ln.split()[0]: ln for ln in doc.splitlines() if ln.strip() and ln.split()[0] in
            {n for n, *_ in OBSERVATION_FIELDS}}
    for name, size, unit, _ in OBSERVATION_FIELDS:
        if name in rows:  # v/omega and leader_v/leader_omega share a row
            cols = rows[name].split()
            assert cols[1] == str(size), (name, cols)
            if unit:
                assert unit.split(",")[0] in rows[name], (name, unit)
    assert sum(s for _, s, *_ in OBSERVATION_FIELDS) == rfe.parallel_env().observation_space("F1").shape[0] == 24


def test_module_and_aec_factory_both_reachable():
    mod = importlib.import_module("rise_formation_env.envs.parallel_env")
    assert callable(rfe.env) and inspect.isfunction(rfe.env)
    assert rfe.parallel_env is mod.parallel_env and rfe.raw_env is mod.FormationParallelEnv


def test_docstring_example_runs_and_prints():
    doc = inspect.cleandoc(rfe.FormationParallelEnv.__doc__)
    block = doc.split("## Example", 1)[1].split("::\n", 1)[1]
    lines = []
    for ln in block.splitlines()[1:]:
        if ln and not ln.startswith("    "):
            break
        lines.append(ln[4:])
    code = "\n".join(lines)
    assert "action_space(a).seed" in code
    outs = []
    for _ in range(2):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(code, {"__name__": "__main__"})
        outs.append(buf.getvalue())
    assert outs[0].startswith("t = 0.200 s") and outs[0] == outs[1]


def test_env_id_is_versioned():
    env = rfe.parallel_env("paper_scenario1", max_cycles=5)
    assert re.fullmatch(r"[a-z_]+_v\d+", env.metadata["name"])
    assert f"``{env.metadata['name']}``" in rfe.FormationParallelEnv.__doc__.split("## Version History")[1]
    assert re.fullmatch(r"[A-Za-z-]+-v\d+", rfe.SINGLE_AGENT_ENV_ID)


def test_registration_is_cheap_and_lazy():
    code = ("import sys, gymnasium, rise_formation_env as r; s = gymnasium.spec(r.SINGLE_AGENT_ENV_ID); "
            "print(isinstance(s.entry_point, str), 'rise_formation_env.envs.vector' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "False"]


def _make(**kw):
    return gym.make(rfe.SINGLE_AGENT_ENV_ID, scenario="rl_followers", agent="F2", max_cycles=40, **kw)


def test_gymnasium_make_passes_env_checker():
    env = _make()
    from gymnasium.utils.env_checker import check_env

    assert env.spec.id == rfe.SINGLE_AGENT_ENV_ID and env.unwrapped.agent == "F2"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # unbounded observation box, unnormalised action box
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_gymnasium_wrappers_apply():
    from gymnasium.wrappers import FlattenObservation, RecordEpisodeStatistics, TimeLimit

    def episode():
        env = RecordEpisodeStatistics(FlattenObservation(TimeLimit(_make(), max_episode_steps=25)))
        obs, _ = env.reset(seed=3)
        env.action_space.seed(3)
        rewards, done = [], False
        while not done:
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            rewards.append(r)
            done = term or trunc
        env.close()
        return obs, rewards, info

    obs, rewards, info = episode()
    assert len(rewards) == info["episode"]["l"] == 25  # TimeLimit (25) before the env's own 40
    assert info["episode"]["r"] == pytest.approx(sum(rewards))
    assert obs.shape == (24,) and np.all(np.isfinite(obs))
    obs2, rewards2, _ = episode()
    assert np.array_equal(obs, obs2) and rewards == rewards2  # same seed, same episode


def test_gymnasium_make_rejects_unknown_agent_and_scenario():
    with pytest.raises(ValueError, match="agent"):
        _make_bad = gym.make(rfe.SINGLE_AGENT_ENV_ID, scenario="rl_followers", agent="F9")  # noqa: F841
    with pytest.raises(ValueError, match="did you mean 'rl_followers'"):
        gym.make(rfe.SINGLE_AGENT_ENV_ID, scenario="rl_follower")
