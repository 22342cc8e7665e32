# From-scratch PPO with the NN/RISE inner loop, fourth run: ppo_turns_nn_rise_decay.yaml (6M agent-steps,
# learning rate decaying linearly to 0) with a [128, 128] network instead of [64, 64], tried for the steady
# F4 bearing bias of the earlier runs. Same reward as every other run (no reweighting).
# Measured (research run, seed 0, 428 s): 5/5 complete on rl_followers_nn_rise 100-104, mean separation
# 0.56x the tuned law (10), mean bearing 1.08x (F4 0.036 rad): worse than ppo_turns_nn_rise_decay. Not shipped.
#   python baselines/train_sb3.py --config configs/train/ppo_turns_nn_rise_wide.yaml --out baselines/models/ppo_turns_nn_rise_wide --work-dir runs/ppo_turns_nn_rise_wide_work --no-progress
algorithm: ppo
scenario: rl_train_turns_nn_rise
eval_scenario: rl_followers_nn_rise
observation: features
residual: null
timesteps: 6000000
num_envs: 16
seed: 0
alive_bonus: 1.0
normalize: true
torch_threads: 1
algo_kwargs: {learning_rate: {linear: 3.0e-4}, n_steps: 128, batch_size: 1280, n_epochs: 5, gamma: 0.98, gae_lambda: 0.95}
policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
reward: {}
