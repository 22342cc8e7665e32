# rl_followers with the paper's torque loop: the followers (and the leader's
# reference policy) still command (v_c, omega_c) every 20 ms, but what tracks
# the held command at every 1 ms physics step is the NN/RISE torque law
# (19)-(21), (30), (31) of the paper instead of the PI loop (action.inner_loop;
# docs/MODEL.md, "Torque inner loop"). Same observation and action spaces as
# rl_followers: models trained there evaluate here.
base: rl_followers
name: rl_followers_nn_rise
description: "rl_followers with the NN/RISE torque law (stabilised_high_gain) tracking the commanded (v_c, omega_c) at every physics step."
action:
  inner_loop: nn_rise
  inner_variant: stabilised_high_gain
