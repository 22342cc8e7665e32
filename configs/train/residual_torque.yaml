# Residual RL on the torque track (rl_torque): the followers' wheel torques are
# nn_rise/stabilised_high_gain's torques plus a learned correction bounded by
# 50 N m per wheel (a sixth of tau_max = 300 N m); with a zero correction the
# policy is the reference, bit for bit. PPO, one network shared by the five followers,
# on the raw observation followed by the reference torques / tau_max (VecNormalize).
# Tried (seed 0, same budget): the features without a normaliser and gamma 0.995, as for
# ppo_torque, completed 5/5 too with a larger mean separation error than these settings.
#   python baselines/train_sb3.py --config configs/train/residual_torque.yaml --out runs/residual_torque
algorithm: ppo
scenario: rl_torque
eval_scenario: rl_torque
observation: raw
residual: {controller: nn_rise, variant: stabilised_high_gain, bound: [50.0, 50.0]}
timesteps: 5000000
num_envs: 16
seed: 0
alive_bonus: 0.0
normalize: true
torch_threads: 1
algo_kwargs: {learning_rate: 3.0e-4, n_steps: 128, batch_size: 1280, n_epochs: 5, gamma: 0.98, gae_lambda: 0.95}
policy_kwargs: {net_arch: [64, 64], log_std_init: -1.5}
reward: {}
