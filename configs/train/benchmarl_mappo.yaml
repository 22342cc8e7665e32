# MAPPO (BenchMARL) on rl_followers with what made SB3's PPO learn (configs/train/ppo_features_lr_decay.yaml):
# the rotation-invariant features, running observation normalisation, gamma 0.98, GAE 0.95, [64, 64] tanh,
# initial action std 0.37 (SB3's log_std_init -1) in the normalised action space, linear learning-rate decay.
# The centralised critics read every follower's normalised features (state: false), not the raw poses, one
# critic per follower (share_critic: false): each follower's reward is its own, and BenchMARL's shared
# centralised critic gives all five the same value (with it, a first run collapsed after 0.35M agent-steps
# and ended 0/5 complete).
#   python baselines/train_benchmarl.py --config configs/train/benchmarl_mappo.yaml --out baselines/models/mappo
algorithm: mappo
task: rl_followers
observation: features
normalize_observations: true
state: false
frames: 307200             # 1.5M agent-steps (SB3 held full episodes after 0.7M)
num_envs: 32
frames_per_batch: 2048     # 32 formations x 64 steps
minibatch_size: 256        # frames: 1280 agent samples
minibatch_iters: 5
lr: 3.0e-4
lr_schedule: linear
gamma: 0.98
lmbda: 0.95
hidden: [64, 64]
activation: tanh
std_init: 0.37
alive_bonus: 1.0
seed: 0
reward_scale: 0.1          # SB3 normalised rewards (VecNormalize); BenchMARL does not: a fixed scale instead
normalize_advantage: true  # SB3's PPO standardises advantages per minibatch
max_grad_norm: 0.5         # SB3's
share_critic: false
