# Held-out test set (never used in training): rl_followers at 7 m/s, above
# every training speed (rl_followers 5 m/s, rl_train_turns 4-6 m/s). The 90 deg
# right turn at 22 s takes 5 s (peak 0.69 rad/s) so that the outer slots
# (3.46 m on the left) stay within v_max: 7 + 0.69 * 3.46 = 9.4 m/s < 10 m/s.
base: rl_followers
name: heldout/speed_fast
description: "Held-out: rl_followers at 7 m/s (above the training speeds), 90 deg right turn over 5 s."
reference:
  kind: bump_turns
  v: 7.0                      # m/s
  turns:
    - {t0: 22.0, duration: 5.0, angle_deg: -90.0}
