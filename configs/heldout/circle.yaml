# Held-out test set (never used in training): rl_followers on a circle of
# radius 20 m at 5 m/s, counter-clockwise from the start (omega_r = v / radius
# = 0.25 rad/s throughout; training saw only isolated turns between straight
# runs). The inner slots (3.46 m to the left) move at 5 - 0.25 * 3.46 = 4.1 m/s,
# the outer ones at 5.9 m/s.
base: rl_followers
name: heldout/circle
description: "Held-out: rl_followers on a 20 m circle (counter-clockwise) at 5 m/s."
reference:
  kind: circle
  v: 5.0
  radius: 20.0                # m
