# Held-out test set (never used in training; rl_train_obstacles is another
# scenario no shipped model trained on): rl_followers on a straight run at
# 5 m/s past four static circles, each on one follower's path (F1 at y = +1.73 m,
# F2 at -1.73, F3 at +3.46, F4 at -3.46), off the leader's lane (Remark 6: the
# leader does not avoid). Sensing as in rl_followers (the nearest obstacle edge,
# eq. 37, within 5 m; other robots count as obstacles), so the per-agent
# observation keeps its layout; a collision ends the episode.
base: rl_followers
name: heldout/obstacles
description: "Held-out: rl_followers on a straight run at 5 m/s past four static obstacles in the followers' paths."
reference:
  kind: constant
  v: 5.0
  omega: 0.0
obstacles:
  robots_as_obstacles: true
  sensing_range: 5.0          # m
  circles:
    - {center: [30.0, 1.9], radius: 0.5}     # F1's path
    - {center: [60.0, -3.7], radius: 0.6}    # F4's path
    - {center: [90.0, 3.7], radius: 0.5}     # F3's path
    - {center: [120.0, -1.9], radius: 0.5}   # F2's path
