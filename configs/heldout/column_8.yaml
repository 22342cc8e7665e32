# Held-out test set (never used in training): column_8 (a single file of 8
# robots, 1.5 m apart, Psi_d = 180 deg, sinusoidal reference at 3 m/s) in
# rl_followers' velocity mode: its seven followers are the agents and command
# (v_c, omega_c) in [-1, 1] every 20 ms with rl_followers' bounds, so a
# five-follower shared policy (one network on each follower's own observation)
# drives it unchanged.
base: rl_followers
name: heldout/column_8
description: "Held-out: column_8 (7 followers, 1.5 m, sinusoid at 3 m/s) in rl_followers' velocity mode."
formation:
  preset: column
  n_followers: 7
  separation: 1.5             # m
reference:
  kind: sinusoid
  v: 3.0                      # m/s
  amplitude: 0.3              # rad/s
  period: 20.0                # s
controlled: [F1, F2, F3, F4, F5, F6, F7]
