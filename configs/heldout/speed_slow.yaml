# Held-out test set (never used in training): rl_followers at 3 m/s, below
# every training speed (rl_followers 5 m/s, rl_train_turns 4-6 m/s). The 90 deg
# right turn at 22 s takes 5 s (peak 2.19 * (pi/2) / 5 = 0.69 rad/s) so that the
# inner slots (3.46 m on the right) still move forward: 3 - 0.69 * 3.46 = 0.6 m/s.
base: rl_followers
name: heldout/speed_slow
description: "Held-out: rl_followers at 3 m/s (below the training speeds), 90 deg right turn over 5 s."
reference:
  kind: bump_turns
  v: 3.0                      # m/s
  turns:
    - {t0: 22.0, duration: 5.0, angle_deg: -90.0}
