# A column (single file) of 8 robots, 1.5 m apart, following a sinusoidal reference.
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
