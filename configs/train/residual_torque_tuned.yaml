# Residual RL on the torque track (rl_torque) on top of the TUNED NN/RISE: as residual_torque.yaml
# (nn_rise/stabilised_high_gain's wheel torques plus a PPO correction), the correction bounded by
# 25 N m per wheel (tried, seed 0: 50 N m as residual_torque completed 5/5 with a larger mean
# separation error, one follower's varying most from seed to seed),
# with the reference's gains replaced by the best of an Optuna search on rl_torque, training seeds
# 0-3 only (rise-formation tune --controller nn_rise --variant stabilised_high_gain --scenario rl_torque
# --params k_s=10:1000:log,beta2=1:100:log,K_beta=1:100:log,alpha0=0.5:30:log,k1=0.5:50:log,k2=0.5:50:log,k3=0.5:50:log
# --trials 80 --seeds 0-3 --batch 2 --workers 2). With a zero correction the policy is that tuned law, bit for bit.
#   python baselines/train_sb3.py --config configs/train/residual_torque_tuned.yaml --out runs/residual_torque_tuned
algorithm: ppo
scenario: rl_torque
eval_scenario: rl_torque
observation: raw
residual:
  controller: nn_rise
  variant: stabilised_high_gain
  bound: [25.0, 25.0]
  params: {k_s: 191.3422694091777, beta2: 6.03379021092527, K_beta: 2.4828461057003466, alpha0: 1.258546456165311, k1: 4.799245538819484, k2: 1.784008613328536, k3: 8.71641446142851}
timesteps: 5000000
num_envs: 16
seed: 0
alive_bonus: 0.0
normalize: true
torch_threads: 1
algo_kwargs: {learning_rate: 3.0e-4, n_steps: 128, batch_size: 1280, n_epochs: 5, gamma: 0.98, gae_lambda: 0.95}
policy_kwargs: {net_arch: [64, 64], log_std_init: -1.5}
reward: {}
