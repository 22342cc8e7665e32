# A larger formation: the wedge extended to 23 followers (24 robots), its two
# outer arms growing behind F3 and F4 (see formation presets), with Scenario I's
# effects. Its turn is gentler than Scenario I's so that every slot stays
# reachable: 60 deg right over 12 s from 15 s (peak 2.19 * (pi/3) / 12 = 0.19
# rad/s), the outer slots (19 m to either side of the leader's path) move at
# 5 + 0.19 * 19.05 = 8.6 m/s and the inner ones forward at 1.4 m/s (Scenario I's
# 90 deg over 4 s would ask 21 m/s of them, and drive the inner arm backwards).
# Its controller is nn_rise/stabilised_chain: arms eleven tiers deep amplify
# heading motion tier by tier with the printed slot (5) (docs/controllers.md,
# "Deep formation trees").
base: paper_scenario1
name: large_wedge_24
description: "Wedge of 24 robots (23 followers), Scenario I effects, 60 deg right turn over 12 s."
formation:
  preset: wedge
  n_followers: 23
reference:
  kind: bump_turns
  v: 5.0
  turns:
    - {t0: 15.0, duration: 12.0, angle_deg: -60.0}
controller:
  name: nn_rise
  variant: stabilised_chain
