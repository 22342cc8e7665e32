# The torque track: Scenario I with the five followers as agents commanding their
# wheel torques (tau_R, tau_L) every 5 ms (5 physics steps of 1 ms, torques held
# between samples), the paper's own action level. The leader is driven by the
# NN/RISE reference policy (stabilised_high_gain). Friction, disturbances (drawn
# per control sample) and sensor noise as in Scenario I; same metrics (Table II).
base: paper_scenario1
name: rl_torque
description: "Scenario I, torque track: followers command wheel torques at 200 Hz (held 5 ms); the leader runs the stabilised NN/RISE policy."
sim:
  physics_steps_per_action: 5    # control sample 5 ms
  max_cycles: 8000               # 40 s
action:
  mode: torque
  normalize: true                # agents act in [-1, 1]: (tau_R, tau_L) = tau_max * a
controlled: [F1, F2, F3, F4, F5]
controller:
  name: nn_rise
  variant: stabilised_high_gain
reward:
  formation: 1.0
  effort: 0.0
  collision: 10.0
