# Held-out test set (never used in training): large_wedge_24 (the wedge of 23
# followers, its outer arms 19 m to either side of the leader's path) in
# rl_followers' velocity mode, all 23 followers agents. Its turn is gentler
# than rl_followers' so that every slot stays reachable within the action
# bounds: 60 deg right over 12 s from 15 s (peak 2.19 * (pi/3) / 12 = 0.19
# rad/s), so the outer slots move at 5 + 0.19 * 19.05 = 8.6 m/s < v_max = 10 m/s
# and the inner ones forward at 1.4 m/s (Scenario I's 90 deg over 4 s would ask
# 21 m/s of them).
base: rl_followers
name: heldout/large_wedge_24
description: "Held-out: large_wedge_24 (23 followers) in rl_followers' velocity mode, 60 deg right turn over 12 s."
formation:
  preset: wedge
  n_followers: 23
reference:
  kind: bump_turns
  v: 5.0
  turns:
    - {t0: 15.0, duration: 12.0, angle_deg: -60.0}
controlled: [F1, F2, F3, F4, F5, F6, F7, F8, F9, F10, F11, F12, F13, F14, F15, F16, F17, F18, F19, F20, F21, F22, F23]
