# Held-out test set (never used in training): rl_followers with every robot's
# plant 25 % lighter than the nominal one: mass 5 -> 3.75 kg, inertia 3 -> 2.25
# kg m^2 (I - m d^2 = 1.65 > 0), and every Table I friction coefficient x 0.75.
# The velocity loop's PI keeps the nominal Mbar (action.mode velocity).
base: rl_followers
name: heldout/plant_light
description: "Held-out: rl_followers with mass, inertia and Table I friction -25 % on every robot."
robot:
  mass: 3.75                  # kg (-25 %)
  inertia: 2.25               # kg m^2 (-25 %)
  friction_table:             # Table I x 0.75 (mu1 N, mu2 N s/m, mu3 N m, mu4 N m s)
    L: [0.375, 0.5625, 0.1875, 0.0225]
    F1: [0.0375, 0.5625, 0.01875, 0.225]
    F2: [0.0075, 0.4875, 0.01875, 0.15]
    F3: [0.01125, 0.1125, 0.0375, 0.1875]
    F4: [0.01875, 0.375, 0.01125, 0.0225]
  friction_default: [0.01875, 0.384375, 0.0215625, 0.14625]   # F1-F4 mean x 0.75 (F5)
