# Held-out test set (never used in training): rl_followers with every robot's
# plant 25 % heavier than the nominal one: mass 5 -> 6.25 kg, inertia 3 -> 3.75
# kg m^2, and every Table I friction coefficient x 1.25. The velocity loop's PI
# keeps the nominal Mbar (action.mode velocity), so the plant no longer matches it.
base: rl_followers
name: heldout/plant_heavy
description: "Held-out: rl_followers with mass, inertia and Table I friction +25 % on every robot."
robot:
  mass: 6.25                  # kg (+25 %)
  inertia: 3.75               # kg m^2 (+25 %)
  friction_table:             # Table I x 1.25 (mu1 N, mu2 N s/m, mu3 N m, mu4 N m s)
    L: [0.625, 0.9375, 0.3125, 0.0375]
    F1: [0.0625, 0.9375, 0.03125, 0.375]
    F2: [0.0125, 0.8125, 0.03125, 0.25]
    F3: [0.01875, 0.1875, 0.0625, 0.3125]
    F4: [0.03125, 0.625, 0.01875, 0.0375]
  friction_default: [0.03125, 0.640625, 0.0359375, 0.24375]   # F1-F4 mean x 1.25 (F5)
