# MASAC (BenchMARL) on rl_followers: the features observation (already O(1); no running normalisation, whose
# drifting statistics would make the replay buffer's old observations stale), gamma 0.98, [64, 64] tanh,
# initial action std 0.37 in the normalised action space; the centralised Q-critics read every follower's
# features (state: false), one critic per follower (share_critic: false, as for MAPPO: each follower's reward
# is its own). 64 gradient steps of 256 frames (1280 agent samples) per 2048 collected frames.
#   python baselines/train_benchmarl.py --config configs/train/benchmarl_masac.yaml --out baselines/models/masac
algorithm: masac
task: rl_followers
observation: features
normalize_observations: false
state: false
frames: 102400             # 0.5M agent-steps
num_envs: 32
frames_per_batch: 2048     # 32 formations x 64 steps
minibatch_size: 256        # frames per gradient step
minibatch_iters: 64        # gradient steps per collected batch
lr: 3.0e-4
gamma: 0.98
hidden: [64, 64]
activation: tanh
std_init: 0.37
alive_bonus: 1.0
seed: 0
share_critic: false
