# Training scenario for learned followers among obstacles: a straight
# run as Scenario II at 4-6 m/s for 30 s, with 2-8 random circles (0.3-0.8 m)
# 15-140 m ahead and up to 6 m to either side, 30 % of them moving at
# 0.2-1 m/s in any direction. A 1.2 m lane along the leader's path is kept free
# (Remark 6: the leader does not avoid obstacles), and no obstacle starts within
# 3 m of a robot. Drawn anew at every reset from the env's seeded generator.
# A moving obstacle may still drift into the leader's lane before the formation
# passes: such an episode ends on the leader's collision (`rise-formation evaluate
# --scenario rl_train_obstacles --controller nn_rise --variant stabilised_high_gain
# --seeds 0-4`: 4/5 complete with 0 follower collisions, seed 4 ends so at 16.4 s).
base: rl_followers
name: rl_train_obstacles
description: "Learning: straight run at 4-6 m/s with 2-8 random static/moving obstacles off the leader's lane, drawn per reset."
sim:
  max_cycles: 1500             # 30 s
reference:
  kind: constant
  v: 5.0
  omega: 0.0
randomize:
  reference:
    speed: [4.0, 6.0]          # m/s
  init:
    offset: [0.2, 0.5]         # m
  obstacles:
    count: [2, 8]
    radius: [0.3, 0.8]         # m
    x: [15.0, 140.0]           # m ahead of the start
    y: [-6.0, 6.0]             # m to the left of the start heading
    lane: 1.2                  # m
    moving: 0.3
    speed: [0.2, 1.0]          # m/s
    heading_deg: [-180.0, 180.0]
    clear_start: 3.0           # m
