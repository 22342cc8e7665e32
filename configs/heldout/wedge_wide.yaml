# Held-out test set (never used in training): rl_followers' wedge with other
# desired separations and bearings: L_d = 2.5 m (2 m in training) and
# Psi_d = +/-135 deg (+/-120 deg), same five followers and reference.
base: rl_followers
name: heldout/wedge_wide
description: "Held-out: rl_followers' wedge at L_d = 2.5 m, Psi_d = +/-135 deg."
formation:
  separation: 2.5             # m
  bearing_deg: 135.0          # deg
