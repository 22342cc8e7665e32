# From-scratch PPO for the followers with the NN/RISE inner loop: ppo_scratch.yaml unchanged except the
# scenarios: trained on rl_train_turns_nn_rise (rl_train_turns with action.inner_loop: nn_rise,
# action.inner_variant: stabilised_high_gain) and evaluated on rl_followers_nn_rise (seeds 100-104).
# One network shared by the five followers, rotation-invariant features, velocity mode in [-1, 1]^2.
# Measured (research run, seed 0, 3M agent-steps, 177 s; evaluated with rise-formation evaluate --policy OUT
# --scenario rl_followers_nn_rise --seeds 100-104): 5/5 complete, mean separation 0.58x the tuned law (10)
# but mean bearing 1.21x (a steady bearing bias on F2 and F4); ppo_turns, trained with the PI inner loop,
# does better on bearing there (0.92x). Not shipped: the shipped model of this setting is
# baselines/models/ppo_turns_nn_rise_decay (configs/train/ppo_turns_nn_rise_decay.yaml).
#   python baselines/train_sb3.py --config configs/train/ppo_turns_nn_rise.yaml --out baselines/models/ppo_turns_nn_rise --work-dir runs/ppo_turns_nn_rise_work --no-progress
algorithm: ppo
scenario: rl_train_turns_nn_rise
eval_scenario: rl_followers_nn_rise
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
