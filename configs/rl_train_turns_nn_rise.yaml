# Training scenario for learned followers with the paper's torque loop:
# rl_train_turns (2-5 random left/right bump turns per reset) with the NN/RISE
# torque law (19)-(21), (30), (31) (stabilised_high_gain) tracking the held
# (v_c, omega_c) at every 1 ms physics step, as in rl_followers_nn_rise
# (action.inner_loop; docs/MODEL.md, "Torque inner loop"). Same observation
# and action spaces as rl_train_turns. rl_followers_nn_rise stays the test set;
# train on seeds disjoint from the evaluation seeds.
base: rl_train_turns
name: rl_train_turns_nn_rise
description: "Learning: rl_train_turns with the NN/RISE torque law (stabilised_high_gain) tracking the commanded (v_c, omega_c) at every physics step."
action:
  inner_loop: nn_rise
  inner_variant: stabilised_high_gain
