# Held-out test set (never used in training): rl_followers along straight
# segments through waypoints at 5 m/s, every corner cut by a 4 s bump turn
# (reference kind waypoints): 45 deg left, 45 deg left, then 90 deg right.
# The 90 deg corner turns as rl_followers' turn does (peak 0.86 rad/s), the
# others at half that rate; the last segment runs past the end of the 40 s.
base: rl_followers
name: heldout/waypoints
description: "Held-out: rl_followers through waypoints at 5 m/s (45 deg left, 45 deg left, 90 deg right)."
reference:
  kind: waypoints
  v: 5.0
  turn_duration: 4.0          # s
  waypoints:
    - [0.0, 0.0]
    - [50.0, 0.0]
    - [80.0, 30.0]
    - [80.0, 70.0]
    - [250.0, 70.0]
