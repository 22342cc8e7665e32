# From-scratch PPO for the followers with the NN/RISE inner loop, third run: ppo_turns_nn_rise_decay.yaml
# (6M agent-steps, learning rate decaying linearly to 0) with SB3's initial log-std at -2 instead of -1
# (exploration std 0.135 of the action bound from the start instead of 0.37; both earlier runs ended at
# std 0.13 with a steady bearing bias on F4). Trained on rl_train_turns_nn_rise, evaluated on
# rl_followers_nn_rise (seeds 100-104). Same reward as every other run (no reweighting).
# Measured (research run, seed 0, 295 s): 5/5 complete, mean separation 0.63x the tuned law (10), mean
# bearing 1.40x (bearing biases on F2, F4 and F5): worse than ppo_turns_nn_rise_decay. Not shipped.
#   python baselines/train_sb3.py --config configs/train/ppo_turns_nn_rise_lowstd.yaml --out baselines/models/ppo_turns_nn_rise_lowstd --work-dir runs/ppo_turns_nn_rise_lowstd_work --no-progress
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
policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}
reward: {}
