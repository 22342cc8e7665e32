# Behaviour cloning of nn_rise/stabilised_high_gain's wheel torques on the torque track (rl_torque):
# expert rollouts with exploration noise on the executed torques (DART; the labels are the
# expert's), an MLP on the rotation-invariant features fitted by mean squared error to the
# expert's torques / tau_max.
#   python baselines/train_bc.py --config configs/train/bc_torque.yaml --out runs/bc_torque
scenario: rl_torque
eval_scenario: rl_torque
observation: features
expert: {controller: nn_rise, variant: stabilised_high_gain}
episodes: 16
action_noise: [20.0, 20.0]
seed: 0
hidden: [128, 128]
activation: tanh
epochs: 20
batch_size: 1024
learning_rate: 1.0e-3
torch_threads: 1
