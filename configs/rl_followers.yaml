# A learning scenario for the SB3 baselines (baselines/train_sb3.py): the five
# followers are the agents and command (v_c, omega_c) every 20 ms, tracked by
# the built-in PI velocity loop at the 1 ms physics step; the leader is driven
# by the NN/RISE reference policy (stabilised variant). Friction, disturbances
# and sensor noise as in Scenario I; same metrics (Table II).
base: paper_scenario1
name: rl_followers
description: "Scenario I for learning: followers command (v_c, omega_c) at 50 Hz; the leader runs the stabilised NN/RISE policy."
sim:
  physics_steps_per_action: 20   # control sample 20 ms
  max_cycles: 2000               # 40 s
action:
  mode: velocity
  v_max: 10.0                    # m/s
  omega_max: 5.0                 # rad/s
  normalize: true                # agents act in [-1, 1]: (v_c, omega_c) = (v_max, omega_max) * a
controlled: [F1, F2, F3, F4, F5]
controller:
  name: nn_rise
  variant: stabilised_high_gain
reward:
  formation: 1.0
  effort: 0.0
  collision: 10.0
