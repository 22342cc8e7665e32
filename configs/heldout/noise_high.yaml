# Held-out test set (never used in training): rl_followers with twice the
# paper's sensor noise and disturbance: std 0.5 (v, omega), 0.2 m (L),
# 0.1 rad (Psi), disturbance torques 4 N(0, 1) (Section IV: 0.25, 0.1 m,
# 0.05 rad, 2 N(0, 1)).
base: rl_followers
name: heldout/noise_high
description: "Held-out: rl_followers with twice the sensor noise and disturbance of Section IV."
effects:
  noise_velocity: 0.5
  noise_separation: 0.2       # m
  noise_bearing: 0.1          # rad
  disturbance_std: 4.0
