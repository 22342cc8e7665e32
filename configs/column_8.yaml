# A column (single file) of 8 robots, 1.5 m apart, following a sinusoidal reference.
# Its controller is nn_rise/stabilised_chain: with the printed slot (5) every tier of a column turns
# up to L_d / d = 3.75 times as fast as its leader, and the seven tiers of stabilised_high_gain
# diverge within half a second (docs/controllers.md, "Deep formation trees").
base: paper_scenario1
name: column_8
description: "Column of 8 robots following a sinusoidal reference."
formation:
  preset: column
  n_followers: 7
  separation: 1.5
reference:
  kind: sinusoid
  v: 3.0
  amplitude: 0.3
  period: 20.0
controller:
  name: nn_rise
  variant: stabilised_chain
