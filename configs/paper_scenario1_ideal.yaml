# Scenario I without disturbances and sensor noise (the "without noise" rows of
# `rise-formation reproduce`).
base: paper_scenario1
name: paper_scenario1_ideal
description: "Scenario I with disturbances and sensor noise switched off."
effects:
  disturbance: false
  noise: false
