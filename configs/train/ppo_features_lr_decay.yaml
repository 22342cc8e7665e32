# From-scratch PPO with a linearly decaying learning rate (no reference controller in the loop) on rl_followers, on the rotation-invariant
# features of rise_formation_env.features. The learner acts in [-1, 1]^2, scaled by
# the action bound (v_max, omega_max); parameter sharing across the five followers.
#   python baselines/train_sb3.py --config configs/train/ppo_features_lr_decay.yaml --out runs/ppo_scratch_decay
algorithm: ppo
scenario: rl_followers
eval_scenario: rl_followers
observation: features
residual: null
timesteps: 6000000
num_envs: 16
seed: 0
alive_bonus: 1.0
normalize: true
torch_threads: 1
algo_kwargs: {learning_rate: {linear: 3.0e-4}, n_steps: 128, batch_size: 1280, n_epochs: 5, gamma: 0.98, gae_lambda: 0.95}
policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
reward: {}
