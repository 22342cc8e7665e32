# Held-out test set (never used in training; see the leaderboard's generalisation
# table): rl_followers with a weaving reference instead of one bump turn.
# omega_r = 0.4 sin(2 pi t / 10 s) rad/s (reference kind sinusoid): the heading
# swings by +/-0.4 * 10 / (2 pi) = +/-0.64 rad (36 deg) every 10 s, for the whole
# 40 s. The outer slots (3.46 m off the leader's path) move at
# 5 +/- 0.4 * 3.46 = 3.6-6.4 m/s, inside v_max = 10 m/s.
base: rl_followers
name: heldout/sinusoid
description: "Held-out: rl_followers weaving, omega_r = 0.4 sin(2 pi t / 10 s) rad/s at 5 m/s."
reference:
  kind: sinusoid
  v: 5.0
  omega: 0.0
  amplitude: 0.4              # rad/s
  period: 10.0                # s
