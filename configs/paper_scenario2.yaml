# Scenario II of the paper (Section IV-B): the wedge among static obstacles in
# the followers' paths and moving obstacles crossing them, off the leader's
# path (Remark 6: the leader does not avoid obstacles). Avoidance gains of
# Section IV-B (K_L = 0.9, K_Psi = 1.5, beta_o = 0.5, kappa = 2) are the
# controller defaults. Straight run at 5 m/s for 20 s.
base: paper_scenario1
name: paper_scenario2
description: "Scenario II: wedge with static obstacles in the followers' paths and moving obstacles crossing them."
sim:
  max_cycles: 20000          # 20 s
reference:
  kind: constant
  v: 5.0
  omega: 0.0
termination:
  on_collision: false        # count collisions in the metrics instead of ending the run
obstacles:
  robots_as_obstacles: true
  sensing_range: 5.0
  circles:
    # static: in the paths of F1 (left arm, y ~ +1.7) and F4 (right outer, y ~ -3.5)
    - {center: [22.0, 2.3], radius: 0.6}
    - {center: [40.0, -3.9], radius: 0.7}
    # moving: one sweeps down across the left arm (F1 at y ~ +1.7, F3 at y ~ +3.5)
    # and reaches y ~ 2.5 as the formation passes x = 55 (t ~ 11 s); the other
    # climbs across the right outer arm (F4, y ~ -3.5) as the formation passes
    # x = 70 (t ~ 14 s). Neither comes within 2 m of the leader's path while
    # the leader is near.
    - {center: [55.0, 8.0], radius: 0.5, path: [[55.0, 8.0], [55.0, 1.5]], speed: 0.5, path_mode: pingpong}
    - {center: [70.0, -12.0], radius: 0.5, velocity: [0.0, 0.6]}
controller:
  name: nn_rise
  variant: paper
