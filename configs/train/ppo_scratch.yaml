# From-scratch PPO for the followers: no reference controller in the loop, one network shared by
# the five followers (make_sb3_vec_env), the rotation-invariant features of rise_formation_env.features,
# velocity mode with the learner acting in [-1, 1]^2, the env's normalised action space
# (action.normalize: true in rl_followers and rl_train_turns: (v_c, omega_c) = (v_max, omega_max) * a).
# Trained on the randomised-turn scenario rl_train_turns only; evaluated on rl_followers (seeds 100-104).
#   python baselines/train_sb3.py --config configs/train/ppo_scratch.yaml --out runs/ppo_scratch
# Measured (research runs, SB3 + these wrappers, seed 0): 5/5 complete on rl_followers 100-104 at
# every checkpoint from 0.5M agent-steps; separation errors within 3x nn_rise/stabilised_high_gain from 1M.
# Why the scaled actions: with the raw Box [-10, 10] x [-5, 5] (SB3's default initial std) and everything
# else equal, the run completes 0/5 at 0.5M (diverging at ~2.5 s: SB3's Gaussian starts at v_c = 0 m/s and
# has not learned to cruise yet) and 0/5 at 1M (all five diverge at 25.6 s, in the turn), 5/5 from 1.5M.
algorithm: ppo
scenario: rl_train_turns
eval_scenario: rl_followers
observation: features
residual: null
timesteps: 3000000
num_envs: 16
seed: 0
alive_bonus: 1.0
normalize: true
torch_threads: 1
algo_kwargs: {learning_rate: 3.0e-4, n_steps: 128, batch_size: 1280, n_epochs: 5, gamma: 0.98, gae_lambda: 0.95}
policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
reward: {}
