# From-scratch PPO for the followers with the NN/RISE inner loop, second run: ppo_turns_nn_rise.yaml with
# twice the agent-steps (6M) and the learning rate decaying linearly to 0 (as ppo_features_lr_decay.yaml),
# tried because the 3M constant-rate run missed the bearing target (a steady bearing bias on F2 and F4).
# Trained on rl_train_turns_nn_rise, evaluated on rl_followers_nn_rise (seeds 100-104). Same reward as
# every other run (the env's formation reward |L_d - L| + |wrap(Psi_d - Psi)|: no reweighting).
# Measured (seed 0, 334 s on the shared machine): 5/5 complete on rl_followers_nn_rise 100-104, mean
# separation 0.49x the tuned law (10) and mean bearing 0.99x (F4 keeps a 0.035 rad bearing bias): better
# than the 3M run on both, still short of 0.8x on bearing. Shipped as baselines/models/ppo_turns_nn_rise_decay.
#   python baselines/train_sb3.py --config configs/train/ppo_turns_nn_rise_decay.yaml --out baselines/models/ppo_turns_nn_rise_decay --work-dir runs/ppo_turns_nn_rise_decay_work --no-progress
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
policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
reward: {}
