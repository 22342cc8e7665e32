# Scenario I of the paper (Section IV-A, MODEL.md): the wedge of Fig. 4
# (L, F1..F5, L_d = 2 m, Psi_d = +/-120 deg) follows a virtual reference at
# v_r = 5 m/s with a 90 deg right turn (C^2 bump, 22 s -> 26 s) over 40 s,
# with Table I friction, disturbances (2 N(0,1)) and sensor noise on, as for Table II.
name: paper_scenario1
description: "Scenario I: obstacle-free wedge, 40 s at 1 ms, disturbances and sensor noise on (Table II)."
sim:
  dt: 0.001                  # s
  physics_steps_per_action: 1
  max_cycles: 40000          # 40 s
effects:
  friction: true
  disturbance: true
  noise: true
formation:
  preset: wedge
  n_followers: 5
  separation: 2.0            # m
  bearing_deg: 120.0         # deg
reference:
  kind: bump_turns
  v: 5.0                     # m/s
  turns:
    - {t0: 22.0, duration: 4.0, angle_deg: -90.0}
init:
  offset: 0.2                # m
obstacles:
  robots_as_obstacles: true
controller:
  name: nn_rise
  variant: paper
