# A larger formation: the wedge extended to 23 followers (24 robots), its two
# outer arms growing behind F3 and F4 (see formation presets).
base: paper_scenario1
name: large_wedge_24
description: "Wedge of 24 robots (23 followers), Scenario I reference and effects."
formation:
  preset: wedge
  n_followers: 23
