"""The learned baselines: residual policies, behaviour cloning, the Minari export, the
training scripts end to end, and the model folder's loading errors."""

import dataclasses
import json
import os
import shutil
import sys

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.envs import vector
from rise_formation_env.learning.model_folders import ModelFileError, ModelMismatchError, SB3Policy, load_policy
from rise_formation_env.learning.residual import ResidualPolicy, zero_correction
from conftest import assert_same_evaluation, residual_learner_and_reference

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "train")

REF = ("nn_rise", "stabilised_high_gain")


def _zero_residual(env):
    ref = controllers.make(*REF[:1], env, variant=REF[1], physical_actions=True)  # the residual composes physically
    return ResidualPolicy(ref, zero_correction, (0.3, 0.5), env.action_map.high, action_map=env.action_map)


# ---------------------------------------------------------------------------
# residual: a zero correction is the reference, bit for bit
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("batched", [True, False])
def test_zero_residual_equals_reference_through_evaluate(batched):
    kw = dict(seeds=[3, 4], batched=batched, max_cycles=80)
    a = rfe.evaluate(REF[0], "rl_followers", variant=REF[1], **kw)
    b = rfe.evaluate(_zero_residual, "rl_followers", **kw)
    assert b.controller == "residual"
    assert_same_evaluation(a, b)


def test_zero_correction_in_the_training_env_equals_reference_steps():
    """learner_vec_env with a = 0 steps exactly the reference's trajectory, across an auto-reset."""
    pytest.importorskip("stable_baselines3")
    E, T = 2, 25
    env, x, venv, ref, obs = residual_learner_and_reference("rl_followers", REF, (0.3, 0.5), E, T, seed=7)
    K = venv.n_agents
    for t in range(2 * T + 5):  # two episode ends (auto-resets)
        np.testing.assert_array_equal(x[:, :obs.shape[-1]], obs.reshape(E * K, -1))
        act = ref.act_batch(obs)
        x, rew, dones, _ = env.step(np.zeros((E * K, 2), np.float32))
        obs, r, te, tr, _ = venv.step(act)
        np.testing.assert_array_equal(rew, r.reshape(-1).astype(np.float32))
        done = (te | tr).any(axis=1)
        if done.any():
            ref.reset_batch(done, [None] * int(done.sum()))
    # the correction moves the action by at most the bound, and by exactly it before clipping
    pol = ResidualPolicy(controllers.make(REF[0], venv, variant=REF[1]), lambda o, u: np.full((len(o), 2), 5.0),
                         (0.3, 0.5), venv.action_map.high)  # physical bound (the space is [-1, 1])
    u_ref = np.array([[1.0, 0.2], [9.9, -4.9]], np.float32)
    np.testing.assert_allclose(pol.compose(u_ref, np.array([[5.0, 5.0], [1.0, -1.0]])),
                               [[1.3, 0.7], [10.0, -5.0]], rtol=1e-6)


# ---------------------------------------------------------------------------
# behaviour cloning and the Minari dataset
# ---------------------------------------------------------------------------


def test_bc_few_seconds_gets_closer_to_the_expert_than_zero_action():
    pytest.importorskip("torch")
    from rise_formation_env.learning.imitation import bc_predict, collect_expert, load_bc, save_bc, train_bc
    from rise_formation_env.learning.model_folders import ObservationNormalizer

    train = collect_expert("rl_followers", *REF, seeds=[1000, 1001], action_noise=(0.3, 0.3), max_cycles=150)
    test = collect_expert("rl_followers", *REF, seeds=[2000], max_cycles=150)
    X, Y = train.pairs()
    assert X.shape == (2 * 5 * 150, 24) and Y.shape == (2 * 5 * 150, 2)
    # the labels are the expert's: with noise the executed actions differ, without they are the labels
    assert not np.array_equal(train.actions, train.expert_actions)
    np.testing.assert_array_equal(test.actions, test.expert_actions)
    norm = ObservationNormalizer(X.mean(0), X.var(0))
    hi = train.action_high
    net = train_bc(norm(X), Y / hi, hidden=(32, 32), epochs=30, batch_size=256, learning_rate=3e-3)
    Xt, Yt = test.pairs()
    pred = bc_predict(net)(norm(Xt)) * hi
    assert np.mean((pred - Yt) ** 2) < 0.5 * np.mean(Yt ** 2)


def test_minari_round_trip(tmp_path):
    pytest.importorskip("minari", reason="the Minari export needs the 'demos' extra")
    from rise_formation_env.cli import main
    from rise_formation_env.learning.imitation import load_minari

    assert main(["demos", "--episodes", "2", "--max-cycles", "40", "--out", str(tmp_path / "ds"),
                 "--dataset-id", "rf/test-v0"]) == 0
    assert os.environ.get("MINARI_DATASETS_PATH") is None or str(tmp_path) not in os.environ["MINARI_DATASETS_PATH"]
    ds = load_minari(tmp_path / "ds", "rf/test-v0")
    assert ds.total_episodes == 2 * 5 and ds.total_steps == 2 * 5 * 40
    ep = next(ds.iterate_episodes())
    assert ep.observations.shape == (41, 24) and ep.actions.shape == (40, 2) and ep.rewards.shape == (40,)
    assert ep.truncations[-1] and not ep.terminations.any()
    np.testing.assert_array_equal(ep.infos["expert_action"][:40], ep.actions)
    # a second export to the same id refuses to overwrite
    assert main(["demos", "--episodes", "1", "--max-cycles", "10", "--out", str(tmp_path / "ds"),
                 "--dataset-id", "rf/test-v0"]) == 2


# ---------------------------------------------------------------------------
# training scripts end to end, the model folder and its errors
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def residual_model(tmp_path_factory):
    pytest.importorskip("stable_baselines3")
    from baselines import train_sb3

    out = tmp_path_factory.mktemp("models") / "res"
    res = train_sb3.main(["--config", os.path.join(CONFIGS, "residual.yaml"), "--timesteps", "500",
                          "--num-envs", "2", "--eval-seeds", "100-101", "--eval-max-cycles", "30",
                          "--out", str(out), "--no-progress"])
    return out, res


def test_train_sb3_end_to_end_with_config(residual_model):
    out, res = residual_model
    for f in ("meta.json", "weights.safetensors", "progress.csv", "metrics.json"):
        assert (out / f).is_file(), f
    assert not (out / "model.zip").exists() and not (out / "normalizer.npz").exists()  # nothing pickled
    meta = json.loads((out / "meta.json").read_text())
    assert meta["network"]["sizes"] == [26, 64, 64, 2] and meta["network"]["normalizer"] is not None
    assert meta["network"]["input_layout"][-1] == ["reference_command", 2] and meta["shared_policy"] is True
    assert meta["kind"] == "residual" and meta["algorithm"] == "ppo" and meta["agent_steps"] >= 500
    assert meta["extra"]["residual"] == {"controller": "nn_rise", "variant": "stabilised_high_gain",
                                         "bound": [0.3, 0.5]}
    assert "--config" in meta["command"] and "1000000-1000001" in meta["train_seeds"]
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["controller"] == "res" and saved["seeds"] == [100, 101] == res["seeds"]
    assert set(saved["per_follower"]) == {"F1", "F2", "F3", "F4", "F5"}


def test_saved_model_reloads_with_identical_actions_and_evaluate_paths_agree(residual_model, tmp_path):
    out, res = residual_model
    venv = vector.make("rl_followers", num_envs=2)
    obs, _ = venv.reset(seed=5)
    acts = []
    for _ in range(2):
        pol = load_policy(out)(venv)
        pol.reset_batch(np.ones(2, bool), [5, 6], num_envs=2)
        acts.append(pol.act_batch(obs))
    np.testing.assert_array_equal(acts[0], acts[1])
    # evaluate_sb3 and `rise-formation evaluate --policy` write the schema of `evaluate --json`, same numbers
    from baselines import evaluate_sb3
    from rise_formation_env.cli import main

    a = evaluate_sb3.main([str(out), "--scenario", "rl_followers", "--seeds", "100-101", "--max-cycles", "30",
                           "--json", str(tmp_path / "a.json")])
    assert main(["evaluate", "--policy", str(out), "--scenario", "rl_followers", "--seeds", "100-101",
                 "--max-cycles", "30", "--json", str(tmp_path / "b.json"), "--quiet"]) == 0
    b = json.loads((tmp_path / "b.json").read_text())
    ref = json.loads(rfe.evaluate("nn_rise", "rl_followers", seeds="100-101", max_cycles=30).to_json())
    assert set(a) == set(b) == set(ref)
    assert a["per_follower"] == b["per_follower"] == res["per_follower"]
    assert (a["controller"], a["variant"]) == (b["controller"], b["variant"]) == ("res", "residual/ppo")


def test_model_folder_errors(residual_model, tmp_path):
    out, _ = residual_model
    fac = load_policy(out)
    with pytest.raises(ModelMismatchError, match="action mode: model 'velocity', env 'torque'"):
        fac(rfe.parallel_env("paper_scenario1"))
    # a shared policy drives any subset of the followers (one network on each one's own observation) ...
    two = rfe.parallel_env("rl_followers", controlled=["F1", "F2"])
    obs, _ = two.reset(seed=0)
    assert set(fac(two).act(obs)) == {"F1", "F2"}
    bad = tmp_path / "m"
    shutil.copytree(out, bad)
    meta = json.loads((bad / "meta.json").read_text())
    meta["shared_policy"] = False  # ... a model that does not declare it only its own agents
    (bad / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ModelMismatchError, match="agents: model"):
        load_policy(bad)(two)
    meta["shared_policy"] = True
    meta["raw_layout"][0][1] = 2
    (bad / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ModelMismatchError, match="observation layout differs"):
        load_policy(bad)(rfe.parallel_env("rl_followers"))
    shutil.copy(out / "meta.json", bad / "meta.json")
    (bad / "weights.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(ModelFileError, match="weights.safetensors: cannot be read"):
        load_policy(bad)(rfe.parallel_env("rl_followers"))
    (bad / "weights.safetensors").unlink()
    with pytest.raises(ModelFileError, match="weights.safetensors: missing"):
        load_policy(bad)(rfe.parallel_env("rl_followers"))
    # the older format (an SB3 zip: cloudpickles) only with the opt-in, and then its errors name the file
    meta = json.loads((out / "meta.json").read_text())
    del meta["network"]
    (bad / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="model.zip: loading this model folder would unpickle"):
        load_policy(bad)
    with pytest.raises(ModelFileError, match="model.zip: missing"):
        load_policy(bad, trust_model=True)(rfe.parallel_env("rl_followers"))
    (bad / "meta.json").write_text("{ not json")
    with pytest.raises(ModelFileError, match="meta.json: corrupt"):
        load_policy(bad)
    with pytest.raises(ModelFileError, match="does not exist"):
        load_policy(tmp_path / "nowhere")
    from rise_formation_env.cli import main

    assert main(["evaluate", "--policy", str(out), "--scenario", "paper_scenario1", "--seeds", "0",
                 "--quiet"]) == 2


def test_train_configs_are_validated(tmp_path):
    from baselines import train_sb3

    cfg = tmp_path / "c.yaml"
    cfg.write_text("algorithm: ppo\ntimestep: 10\n")
    with pytest.raises(SystemExit, match=r"unknown keys \['timestep'\]"):
        train_sb3.main(["--config", str(cfg)])
    with pytest.raises(SystemExit, match="eval_seeds"):
        train_sb3.main(["--config", os.path.join(CONFIGS, "residual.yaml"), "--eval-seeds", "1000000"])
    for name in sorted(os.listdir(CONFIGS)):  # every shipped config is valid
        if name.endswith(".yaml"):
            import yaml

            data = yaml.safe_load(open(os.path.join(CONFIGS, name)))
            if name.startswith("benchmarl_"):
                from baselines.train_benchmarl import BenchMARLTrainConfig as config_class
            elif "algorithm" in data:
                config_class = train_sb3.TrainConfig
            else:
                from baselines.train_bc import BCConfig as config_class
            config_class(**data)


def test_training_script_skeleton(tmp_path):
    """The shared parts of the training scripts: recorded command, seeds, config loading."""
    from baselines import train_bc, train_sb3, training_script as ts

    assert ts.command_line("train_x.py", ["--out", "a b", "--seed", "3"]) == \
        "python baselines/train_x.py --out 'a b' --seed 3"
    assert ts.command_line("train_x.py", []) == "python baselines/train_x.py"
    assert ts.train_seed_range(2, 3) == range(ts.TRAIN_SEED_BASE + 2 * ts.SEED_STRIDE,
                                              ts.TRAIN_SEED_BASE + 2 * ts.SEED_STRIDE + 3)
    assert list(train_sb3.TrainConfig(seed=2, num_envs=3).train_seeds()) == \
        train_bc.BCConfig(seed=2, episodes=3).train_seeds() == list(ts.train_seed_range(2, 3))
    bad = tmp_path / "list.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(SystemExit, match=r"train_bc: .*list.yaml: a mapping of training keys expected"):
        train_bc.load_config(str(bad), {})
    with pytest.raises(SystemExit, match=r"train_sb3: --config: no such file"):
        train_sb3.load_config(str(tmp_path / "missing.yaml"), {})
    with pytest.raises(SystemExit, match=r"^train_sb3: config: seed: an integer in \[0, 999\], got 1000$"):
        train_sb3.load_config(None, {"seed": 1000})
    with pytest.raises(SystemExit, match=r"^train_bc: config: episodes: at most 1000, got 1001$"):
        train_bc.load_config(None, {"episodes": 1001})


def test_linear_schedules_in_algo_kwargs():
    from baselines import train_sb3

    f = train_sb3._schedule("learning_rate", {"linear": 3e-4})
    assert f(1.0) == 3e-4 and f(0.5) == 1.5e-4 and f(0.0) == 0.0
    assert train_sb3._schedule("n_steps", 128) == 128
    with pytest.raises(SystemExit, match="algo_kwargs.clip_range"):
        train_sb3._schedule("clip_range", {"cosine": 0.2})


def test_shipped_bc_model_loads_and_matches_its_meta():
    folder = os.path.join(os.path.dirname(CONFIGS), "..", "baselines", "models", "bc")
    if not os.path.isdir(folder):
        pytest.skip("no shipped bc model")
    pytest.importorskip("torch")
    fac = load_policy(folder)
    assert fac.meta.kind == "bc" and fac.meta.agent_steps > 0
    venv = vector.make("rl_followers", num_envs=1)
    obs, _ = venv.reset(seed=100)
    a = fac(venv).act_batch(obs)
    assert a.shape == (1, 5, 2) and np.all(np.abs(a) <= venv.single_action_space.high)


def test_sb3_policy_batched_equals_dict_form():
    class Linear:  # a stand-in model with SB3's predict signature
        def predict(self, obs, deterministic=True):
            return np.tanh(obs[:, :2] * 0.1), None

    env = rfe.parallel_env("rl_followers", max_cycles=5)
    obs, _ = env.reset(seed=0)
    pol = SB3Policy(Linear(), env)
    by_dict = pol.act(obs)
    stacked = np.stack([obs[a] for a in env.possible_agents])[None]
    batched = pol.act_batch(stacked)[0]
    for k, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(by_dict[a], batched[k])


def _lb_row(label, kind, seps, brgs=None, diverged=0, wall=None, collided=0, tuned=None):
    """A fake leaderboard row (the JSON of an evaluation over seeds 100-104 plus label, kind, meta)."""
    brgs = brgs or [s / 2 for s in seps]
    seeds = [100, 101, 102, 103, 104]
    pf = {f"F{k + 1}": {"separation_error_m": s, "separation_error_m_std": 0.001, "bearing_error_rad": b,
                        "bearing_error_rad_std": 0.002} for k, (s, b) in enumerate(zip(seps, brgs))}
    meta = None if wall is None else {"train_wall_time_s": wall, "algorithm": "ppo", "agent_steps": 1000,
                                      "name": label}
    done = seeds[diverged + collided:]
    per_seed = [{"seed": s, "separation_error_m": {f: v["separation_error_m"] * (1 + 0.1 * (k - 2))
                                                   for f, v in pf.items()},
                 "bearing_error_rad": {f: v["bearing_error_rad"] for f, v in pf.items()}} for k, s in enumerate(seeds)]
    return {"label": label, "kind": kind, "per_follower": pf, "seeds": seeds, "completed_seeds": done,
            "diverged": {"count": diverged, "per_seed": [{"seed": s, "diverged": k < diverged,
                                                          "time_s": 1.5 if k < diverged else None}
                                                         for k, s in enumerate(seeds)]},
            "collisions": {"total": collided}, "min_clearance_m": {"robots": 1.25, "obstacles": None},
            "saturation_time_s": {f"F{k + 1}": 0.1 * k for k in range(len(seps))},
            "control_effort": {"rms_wheel_torque_Nm": {f"F{k + 1}": 10.0 for k in range(len(seps))}},
            "per_seed": per_seed, "meta": meta, **({"tuned": tuned} if tuned else {})}


def _lb_track(leaderboard, targets):
    return leaderboard.Track(
        key="fake", title="Fake track", scenario="rl_followers", action_mode="velocity",
        rows=(leaderboard.RowSpec("law (10), paper gains", "analytic", "nn_rise", "stabilised_high_gain"),
              leaderboard.RowSpec("law (10), tuned", "tuned", "nn_rise", "stabilised_high_gain",
                                  tuned="configs/tuned/x.json")),
        reference="law (10), paper gains", tuned_reference="law (10), tuned", targets=targets, note="A fake track.")


TUNED_FILE = {"scenario": "rl_followers", "best_params": {"k1": 3.0, "k3": 1.5}, "seeds": [0, 1, 2, 3, 4, 5],
              "trials": 100, "wall_time_s": 336.0, "command": "rise-formation tune ...", "overrides": {},
              "budget": {"trials": 100, "seeds": 6, "episode_samples": 2000, "agents": 5, "agent_steps": 6000000}}


def test_leaderboard_benchmarl_target_is_stated_against_the_paper_gain_row():
    """MAPPO/IPPO/MASAC and RLlib PPO: 5/5 complete and mean separation <= 1.5x the paper-gain reference (not the tuned row)."""
    from baselines import leaderboard as lb

    tr = _lb_track(lb, (lb.TargetSpec("marl_mean", 1.5),))
    paper = _lb_row("law (10), paper gains", "analytic", [0.2, 0.2, 0.4, 0.4, 0.4])            # mean 0.32
    tuned = dict(_lb_row("law (10), tuned", "tuned", [0.1] * 5, tuned=TUNED_FILE), tuned_path="configs/tuned/x.json")
    rows = [paper, tuned,
            _lb_row("mappo", "benchmarl", [0.4, 0.4, 0.5, 0.5, 0.6], wall=60.0),                # 0.48 = 1.5x: met
            _lb_row("ippo", "benchmarl", [0.4, 0.4, 0.5, 0.5, 0.61], wall=60.0),               # 1.506x: missed
            _lb_row("masac", "benchmarl", [0.1] * 5, diverged=1, wall=60.0),                   # 4/5: missed
            _lb_row("rllib_ppo", "rllib", [0.3] * 5, wall=60.0)]                               # 0.9375x: met
    got = {what: (ok, ev) for what, ok, ev in lb.targets(tr, rows)}
    met = {k.split("`")[1]: v for k, v in got.items()}
    assert met["mappo"][0] is True and "= 1.500x" in met["mappo"][1]
    assert met["ippo"][0] is False and "= 1.506x" in met["ippo"][1]
    assert met["masac"][0] is False and met["masac"][1].startswith("4/5 complete")
    assert met["rllib_ppo"][0] is True and "= 0.938x" in met["rllib_ppo"][1]
    assert lb.targets(tr, [paper, tuned])[0][1] is False  # no BenchMARL model shipped: missed, said so


def test_leaderboard_targets_are_computed_against_the_tuned_row():
    from baselines import leaderboard as lb

    tr = _lb_track(lb, (lb.TargetSpec("scratch_per_follower", 3.0), lb.TargetSpec("residual_mean", 0.9),
                        lb.TargetSpec("bc_complete"), lb.TargetSpec("best_both", 0.8)))
    paper = _lb_row("law (10), paper gains", "analytic", [0.2, 0.2, 0.4, 0.4, 0.4])
    tuned = dict(_lb_row("law (10), tuned", "tuned", [0.1, 0.1, 0.2, 0.2, 0.2], tuned=TUNED_FILE),
                 tuned_path="configs/tuned/x.json")
    other = dict(tuned, tuned_path="configs/tuned/y.json", tuned=dict(TUNED_FILE, wall_time_s=2400.0))
    rows = [paper, tuned,
            _lb_row("res", "residual", [0.09, 0.09, 0.18, 0.18, 0.16], wall=100.0),    # 0.14 / 0.16 = 0.875x: met
            _lb_row("bc", "bc", [0.1] * 5, collided=1, wall=2000.0),                    # 4/5, 33 min: missed
            _lb_row("scr", "sb3", [0.29, 0.31, 0.5, 0.5, 0.5], wall=60.0),             # F2 3.1x the tuned: missed
            _lb_row("good", "sb3", [0.07, 0.07, 0.15, 0.15, 0.15], [0.05, 0.05, 0.1, 0.1, 0.1], wall=60.0)]
    got = {what: (ok, ev) for what, ok, ev in lb.targets(tr, rows)}
    res = next(v for k, v in got.items() if k.startswith("residual"))
    assert res[0] and "0.875x" in res[1] and "(vs paper gains 0.44x)" in res[1]
    assert not next(v for k, v in got.items() if k.startswith("behaviour"))[0]
    scr = next(v for k, v in got.items() if k.startswith("from-scratch `scr`"))
    assert not scr[0] and "F2 3.10x" in scr[1] and "F1 2.90x" in scr[1]
    # best learned: 'good', separation 0.118 / 0.16 = 0.74x, bearing 0.08 / 0.08 = 1.00x: missed on bearing
    best = next(v for k, v in got.items() if k.startswith("the best learned"))
    assert not best[0] and "best `good`" in best[1] and "= 0.74x" in best[1] and "= 1.00x" in best[1]
    assert best[1].endswith("missed on bearing")
    walls = {k: ok for k, ok, _ in lb.budget_targets(rows + [other])}   # one line per tuned file
    assert walls == {"tuning of `law (10), tuned` (`configs/tuned/x.json`) runs in <= 30 min wall": True,
                     "tuning of `law (10), tuned` (`configs/tuned/y.json`) runs in <= 30 min wall": False,
                     "`res` trains in <= 30 min wall (meta.json)": True,
                     "`bc` trains in <= 30 min wall (meta.json)": False,
                     "`scr` trains in <= 30 min wall (meta.json)": True,
                     "`good` trains in <= 30 min wall (meta.json)": True}


def test_leaderboard_track_tables_build_from_a_tiny_fake_result_set():
    from baselines import leaderboard as lb

    tr = _lb_track(lb, (lb.TargetSpec("best_both", 0.8),))
    rows = [_lb_row("law (10), paper gains", "analytic", [0.2] * 5),
            _lb_row("law (10), tuned", "tuned", [0.1] * 5, tuned=TUNED_FILE),
            _lb_row("ppo", "sb3", [0.05] * 5, [0.02] * 5, wall=60.0),
            lb._not_evaluated("not evaluated (needs the 'rl' extra: pip install ...)", label="bc", kind="bc",
                              meta={"algorithm": "bc"})]
    t = lb.tables(tr, rows)
    summary = t["summary"].splitlines()
    assert summary[0].startswith("| policy | kind | completed | diverged (first at) | collisions | least clearance")
    # mean separation 0.05 m, its spread over seeds (per-seed means 0.04, 0.045, 0.05, 0.055, 0.06: std 0.00707),
    # bearing 0.02 (no spread), ratios to the tuned row (0.1 m, 0.05 rad), saturation mean 0.2 s, 10 N m
    assert ("| ppo | sb3/ppo | 5/5 | 0/5 | 0 | 1.250 | 0.0500 ± 0.0071 | 0.0200 ± 0.0000 | 0.50x, 0.40x | 0.200 | "
            "10.0 | 1,000 agent-steps, 1.0 min | 1 |") in summary
    assert "| law (10), tuned | tuned | 5/5 | 0/5 | 0 | 1.250 |" in t["summary"]
    assert "tuned: 6,000,000 agent-steps, 5.6 min |" in t["summary"]
    assert "| bc | bc/bc | not evaluated (needs the 'rl' extra: pip install ...) |" in t["summary"]
    assert "| ppo | 0.0500 ± 0.0010 | 0.0500 ± 0.0010 |" in t["separation"]
    assert "| ppo | 0.0200 ± 0.0020 |" in t["bearing"]
    assert "**met** | best `ppo`" in t["targets"]
    budgets = lb.tuning_budgets(rows)
    assert "| law (10), tuned | rl_followers |" in budgets and "100 × 6 × 2000 × 5 = 6,000,000" in budgets
    assert "k1 = 3, k3 = 1.5 | 0-5 |" in budgets
    ov = lb.overview_table([(tr, rows)])
    assert "| Fake track | `rl_followers` | 0.2000 m, 0.1000 rad | 0.1000 m, 0.0500 rad | ppo: 0.0500 m, 0.0200 rad " \
           "| 0.50x, 0.40x | 1/1 |" in ov


def test_every_track_of_the_leaderboard_is_well_formed():
    from baselines import leaderboard as lb

    assert len({t.key for t in lb.TRACKS}) == len(lb.TRACKS)
    for tr in lb.TRACKS:
        labels = [r.label for r in tr.rows]
        assert len(set(labels)) == len(labels) and tr.reference in labels
        assert tr.tuned_reference in labels and all(s.check in lb.TARGET_CHECKS for s in tr.targets)
        for r in tr.rows:
            assert (r.factory in lb.FACTORIES) if r.kind == "baseline" else r.controller is not None
            if r.kind == "tuned":
                assert r.tuned.startswith("configs/tuned/") and "rise-formation tune" in r.tune_command
                if os.path.exists(os.path.join(lb.ROOT, r.tuned)):   # a shipped file belongs to its row
                    data = lb.read_tuned(r, tr, {100, 101, 102, 103, 104})
                    assert data["budget"]["agent_steps"] > 0 and data["wall_time_s"] <= lb.WALL_LIMIT_S


def test_train_bc_writes_a_weights_only_folder(tmp_path):
    pytest.importorskip("torch")
    from baselines import train_bc
    from rise_formation_env.learning.model_folders import pickled_files, read_meta

    train_bc.main(["--episodes", "2", "--epochs", "2", "--max-cycles", "30", "--eval-seeds", "100",
                   "--out", str(tmp_path)])
    assert sorted(os.listdir(tmp_path)) == ["meta.json", "metrics.json", "progress.csv", "weights.safetensors"]
    meta = read_meta(tmp_path)
    assert meta.kind == "bc" and meta.network.squash == "none" and meta.network.normalizer is not None
    assert pickled_files(str(tmp_path), meta) == [] and meta.shared_policy
    venv = vector.make("rl_followers", num_envs=1, max_cycles=30)
    obs, _ = venv.reset(seed=100)
    a = load_policy(tmp_path)(venv).act_batch(obs)
    assert a.shape == (1, 5, 2) and np.all(np.abs(a) <= venv.single_action_space.high)


def test_leaderboard_says_which_extras_and_marks_rows_it_cannot_evaluate(tmp_path, monkeypatch, capsys):
    """Without an extra, the rows needing it are marked 'not evaluated (needs the X extra: pip install ...)'
    and every other row is still evaluated and written (no traceback)."""
    pytest.importorskip("torch", reason="the behaviour-cloning row needs torch (the 'rl' extra)")
    from baselines import leaderboard
    import rise_formation_env.learning.model_folders as learned

    models = os.path.join(os.path.dirname(__file__), "..", "baselines", "models")
    monkeypatch.setattr(leaderboard, "_models", lambda: [os.path.join(models, "bc"), os.path.join(models, "mappo")])
    real = learned.model_requirements   # as if mappo's folder were of the older, pickled format
    monkeypatch.setattr(learned, "model_requirements", lambda meta: ("benchmarl", ("no_such_module_xyz",))
                        if meta.kind == "benchmarl" else real(meta))
    out = tmp_path / "lb.md"
    doc = leaderboard.main(["--out", str(out), "--seeds", "100", "--max-cycles", "5", "--robustness-seeds", "",
                            "--tracks", "kinematic_pi"])
    cap = capsys.readouterr()
    assert "extra 'benchmarl' for mappo: MISSING here (no_such_module_xyz)" in cap.out
    assert "extra 'rl' for bc: installed" in cap.out
    hint = "not evaluated (needs the 'benchmarl' extra: pip install \"rise-formation-env[benchmarl]\")"
    assert out.read_text(encoding="utf-8") == doc
    summary = doc.split("### Summary", 1)[1].split("##", 1)[0]
    assert f"| mappo | benchmarl/mappo | {hint} |" in summary
    assert "| bc | bc/bc | 1/1 |" in summary and "| law (10), paper gains | analytic | 1/1 |" in summary
    assert "1 row(s) not evaluated" in cap.err and "mappo" in cap.err


def test_leaderboard_mpc_row_is_evaluated_with_its_extra_and_marked_without(monkeypatch):
    """The kinematic PI track's MPC row: evaluated like law (10) when the `mpc` extra is there (its solver
    statistics in the row), 'not evaluated (needs the 'mpc' extra: pip install ...)' without it, and named
    by the extras note either way."""
    from baselines import leaderboard as lb

    tr = lb.track("kinematic_pi")
    assert lb.MPC_ROW in tr.rows
    small = dataclasses.replace(tr, rows=(lb.MPC_ROW,))
    monkeypatch.setattr(lb, "_models", lambda: [])
    assert "MPC (receding-horizon QP) (kinematic_pi)" in lb.required_extras()["mpc"]
    monkeypatch.setitem(lb.ROW_EXTRAS, "mpc", lambda: "no module named osqp")
    (row,) = lb.evaluate_rows(small, "100", 4, progress=lambda m: None)
    assert row["not_evaluated"] == "not evaluated (needs the 'mpc' extra: pip install \"rise-formation-env[mpc]\")"
    assert "extra 'mpc' for MPC (receding-horizon QP) (kinematic_pi): MISSING here (mpc)" in lb.extras_note()
    assert not [t for t in lb.targets(small, [row]) if "MPC" in t[0]]  # no "its targets" line for it
    pytest.importorskip("osqp")
    monkeypatch.setitem(lb.ROW_EXTRAS, "mpc", lambda: None)
    (row,) = lb.evaluate_rows(small, "100", 6, progress=lambda m: None)
    assert not row.get("not_evaluated") and row["controller"] == "mpc"
    assert row["params"]["dt"] == 0.04 and row["solver"]["solves"] == 5 * 3  # 5 followers, 6 samples / 2


def test_training_seed_clash_reads_the_training_range_not_the_evaluation_seeds():
    """A model's ``train_seeds`` text names its reset seeds and, often, the evaluation seeds it never
    used: only the former can clash with the leaderboard's evaluation seeds."""
    from types import SimpleNamespace

    from baselines import leaderboard as lb

    used = {100, 101, 102, 103, 104}
    text = lambda s: SimpleNamespace(train_seeds=s)  # noqa: E731
    assert lb._train_seed_clash(text("RLlib seed 0: reset seeds 0-8 (...); evaluation seeds 100-104 never used"),
                                used) == set()
    assert lb._train_seed_clash(text("evaluation seeds 100-104 never used"), used) == set()
    assert lb._train_seed_clash(text("reset seeds 90-102; evaluation seeds 100-104"), used) == {100, 101, 102}
