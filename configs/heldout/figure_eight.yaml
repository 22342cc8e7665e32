# Held-out test set (never used in training): rl_followers on a figure-eight
# of period 40 s at 5 m/s: a full left loop then a full right loop, each two
# bump half-turns of 180 deg over 10 s (reference kind figure_eight). Peak turn
# rate 2.19 * pi / 10 s = 0.69 rad/s: the outer slots (3.46 m off the path)
# move at up to 5 + 2.4 = 7.4 m/s < v_max = 10 m/s, the inner ones at >= 2.6 m/s.
base: rl_followers
name: heldout/figure_eight
description: "Held-out: rl_followers on a figure-eight (left loop, right loop; period 40 s) at 5 m/s."
reference:
  kind: figure_eight
  v: 5.0
  period: 40.0                # s
