# Training scenario for learned followers: rl_followers with a new
# reference at every reset, drawn from the env's seeded generator: 2-5 C^2 bump
# turns, left or right, 30-100 deg over 4-6 s, 2-8 s apart, at 4-6 m/s, and
# initial offsets up to 0.2-0.5 m. The ranges keep every slot reachable within
# the action bounds: the peak turn rate, 2.19 * 100 deg / 4 s = 0.95 rad/s,
# moves the outer slots (3.5 m off the leader's path) at 6 + 3.3 = 9.3 m/s
# < v_max = 10 m/s and the inner ones forward at 4 - 3.3 = 0.7 m/s.
# The paper's scenarios (rl_followers: one 90 deg turn over 4 s at 5 m/s)
# stay the test set; train on seeds disjoint from the evaluation seeds.
base: rl_followers
name: rl_train_turns
description: "Learning: rl_followers with 2-5 random left/right bump turns (30-100 deg, 4-6 s) at 4-6 m/s, drawn per reset."
randomize:
  reference:
    turns: [2, 5]
    first_turn: [3.0, 10.0]    # s
    gap: [2.0, 8.0]            # s, end of a turn to the start of the next
    duration: [4.0, 6.0]       # s
    angle_deg: [30.0, 100.0]   # deg, magnitude
    direction: both
    speed: [4.0, 6.0]          # m/s
  init:
    offset: [0.2, 0.5]         # m
