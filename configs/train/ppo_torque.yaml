# From-scratch PPO on the torque track (rl_torque): no reference controller in the loop, the
# followers' actions are their wheel torques every 5 ms (the learner acts in [-1, 1]^2, the env
# maps a to tau_max * a, tau_max = 300 N m), one network shared by the five followers, on the
# rotation-invariant features of rise_formation_env.learning.features.
#   python baselines/train_sb3.py --config configs/train/ppo_torque.yaml --out runs/ppo_torque
# log_std_init -2.5: SB3's Gaussian starts with a 0.08 * 300 = 25 N m spread per wheel (the
# analytic laws' RMS torque is 40-70 N m). gamma 0.995 at 5 ms is a 1 s horizon, the time a torque
# takes to show in the formation error. normalize: false: the features are already O(1) by design,
# and with SB3's running observation normaliser (VecNormalize) the training return rose until about
# 2.5M agent-steps and then collapsed (research runs, seed 0: with gamma 0.99 and a constant learning
# rate a follower ended 5 m off its slot at 5M; with these settings and the normaliser the
# deterministic policy diverged on every evaluation seed at 4M), consistent with the normaliser's
# shrinking variance of the errors raising the policy's effective feedback gain as it improves.
algorithm: ppo
scenario: rl_torque
eval_scenario: rl_torque
observation: features
residual: null
timesteps: 4000000
num_envs: 16
seed: 0
alive_bonus: 1.0
normalize: false
torch_threads: 1
algo_kwargs: {learning_rate: {linear: 3.0e-4}, n_steps: 128, batch_size: 1280, n_epochs: 5, gamma: 0.995, gae_lambda: 0.95}
policy_kwargs: {net_arch: [64, 64], log_std_init: -2.5}
reward: {}
