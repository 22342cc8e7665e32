# Behaviour cloning of nn_rise/stabilised_high_gain (velocity mode) on rl_followers
# expert rollouts with exploration noise on the executed command
# (DART; the labels are the expert's), an MLP fitted by mean squared error.
#   python baselines/train_bc.py --config configs/train/bc.yaml --out runs/bc
scenario: rl_followers
eval_scenario: rl_followers
observation: raw
expert: {controller: nn_rise, variant: stabilised_high_gain}
episodes: 24
action_noise: [0.3, 0.3]
seed: 0
hidden: [128, 128]
activation: tanh
epochs: 20
batch_size: 1024
learning_rate: 1.0e-3
torch_threads: 1
