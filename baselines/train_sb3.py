"""Train a Stable-Baselines3 agent on the formation and score it on Table II's metrics.

Every (environment, follower) pair is one SB3 environment of
``rise_formation_env.vector.make_sb3_vec_env`` (parameter sharing across the
followers); the leader is driven by the scenario's reference policy. After
training, the policy is evaluated with ``rise_formation_env.evaluate`` on the
same scenario and seeds as the reference controllers, so the numbers compare
directly.

Example (about 1-2 minutes on 2 cores)::

    python baselines/train_sb3.py --algo ppo --timesteps 200000 --out runs/ppo

Needs the ``rl`` extra (``pip install "rise-formation-env[rl]"``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

ALGOS = ("ppo", "sac", "td3", "a2c")


def _alive_bonus_class():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class AliveBonus(VecEnvWrapper):
        """Adds a constant to every training reward (a training choice; evaluation uses Table II metrics)."""

        def __init__(self, venv, bonus: float):
            super().__init__(venv)
            self.bonus = bonus

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            return obs, rew + self.bonus, done, infos

    return AliveBonus


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="rl_followers", help="scenario name or YAML path (default: rl_followers)")
    p.add_argument("--algo", default="ppo", choices=ALGOS)
    p.add_argument("--timesteps", type=int, default=200_000, help="total agent-steps of training")
    p.add_argument("--num-envs", type=int, default=8, help="formations simulated in one batch")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seeds", default="0-4", help="evaluation seeds, e.g. 0-4")
    p.add_argument("--eval-max-cycles", type=int, default=None, help="shorter evaluation episodes (env steps)")
    p.add_argument("--out", default="runs/sb3", help="output folder (model, normaliser, metrics JSON)")
    p.add_argument("--no-normalize", action="store_true", help="do not normalise observations/rewards")
    p.add_argument("--alive-bonus", type=float, default=1.0,
                   help="reward added per step during training only (the env's reward is a negative error, "
                        "so without it ending an episode early by colliding or diverging pays)")
    return p


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    try:
        import stable_baselines3 as sb3
        from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
    except ImportError as exc:  # pragma: no cover
        raise SystemExit(f"{exc}: pip install 'rise-formation-env[rl]'") from None

    import rise_formation_env as rfe
    from rise_formation_env.learned import ObservationNormalizer, SB3Policy, meta_for, write_meta
    from rise_formation_env.vector import make_sb3_vec_env

    AliveBonus = _alive_bonus_class()
    os.makedirs(args.out, exist_ok=True)
    venv = make_sb3_vec_env(args.scenario, num_envs=args.num_envs)
    venv.seed(args.seed)
    if args.alive_bonus:
        venv = AliveBonus(venv, args.alive_bonus)
    venv = VecMonitor(venv)
    norm = None
    if not args.no_normalize:
        venv = norm = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0)
    cls = getattr(sb3, args.algo.upper())
    kwargs = dict(seed=args.seed, verbose=0, device="cpu")
    if args.algo == "ppo":
        n_steps = max(16, 2048 // venv.num_envs)
        kwargs.update(n_steps=n_steps, batch_size=max(16, n_steps * venv.num_envs // 8))
    model = cls("MlpPolicy", venv, **kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps)
    train_s = time.perf_counter() - t0
    model.save(os.path.join(args.out, "model"))
    if norm is not None:
        norm.save(os.path.join(args.out, "vecnormalize.pkl"))
        ObservationNormalizer.from_vecnormalize(norm).save(os.path.join(args.out, "normalizer.npz"))
        norm.training = False
    probe = rfe.parallel_env(args.scenario)
    write_meta(args.out, meta_for(
        probe, name=os.path.basename(os.path.normpath(args.out)), kind="sb3", algorithm=args.algo,
        scenario=args.scenario, observation="raw", observation_dim=int(venv.observation_space.shape[0]),
        agent_steps=int(model.num_timesteps), train_wall_time_s=train_s, train_seeds=f"training seed {args.seed}",
        command="python baselines/train_sb3.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        extra={"num_envs": args.num_envs, "alive_bonus": args.alive_bonus, "normalize": not args.no_normalize}))
    probe.close()

    overrides = {} if args.eval_max_cycles is None else {"max_cycles": args.eval_max_cycles}
    result = rfe.evaluate(lambda env: SB3Policy(model, env, norm), args.scenario, seeds=args.eval_seeds,
                          **overrides)
    print(result.table())
    out = json.loads(result.to_json())
    out.update(controller=f"sb3_{args.algo}", variant=f"{args.timesteps}_steps", train_wall_time_s=train_s)
    with open(os.path.join(args.out, "metrics.json"), "w", encoding="utf-8") as fh:
        json.dump(out, fh, indent=2)
    print(f"trained {args.timesteps} agent-steps in {train_s:.1f} s; wrote {args.out}/model.zip, metrics.json")
    return out


if __name__ == "__main__":
    main()
