# Residual RL on top of nn_rise/stabilised_high_gain in velocity mode:
# the action is the reference law's command plus a learned correction bounded by
# (0.3 m/s, 0.5 rad/s); with a zero correction the policy is the reference.
#   python baselines/train_sb3.py --config configs/train/residual.yaml --out runs/residual
algorithm: ppo
scenario: rl_followers
eval_scenario: rl_followers
observation: raw
residual: {controller: nn_rise, variant: stabilised_high_gain, bound: [0.3, 0.5]}
timesteps: 3000000
num_envs: 16
seed: 0
alive_bonus: 0.0
normalize: true
torch_threads: 1
algo_kwargs: {learning_rate: 3.0e-4, n_steps: 128, batch_size: 1280, n_epochs: 5, gamma: 0.98, gae_lambda: 0.95}
policy_kwargs: {net_arch: [64, 64], log_std_init: -1.5}
reward: {}
