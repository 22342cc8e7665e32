# BenchMARL task: the five followers of rl_followers learn (v_c, omega_c) commands
# at 50 Hz; the leader runs the stabilised NN/RISE policy. One group "agents".
# Fields: rise_formation_env.benchmarl_task.FormationTaskConfig.
scenario: rl_followers
max_steps: 2000          # env steps per episode (40 s at 20 ms), also BenchMARL's evaluation length
overrides: {}            # config overrides by dotted name, e.g. {noise: false}
alive_bonus: 1.0         # per agent and step: staying in formation beats diverging early
reward_scale: 1.0        # training reward = (reward + alive_bonus) * reward_scale
observation: raw         # raw (24 per agent) or features (rise_formation_env.learning.features, 27 per agent)
normalize_observations: false  # running mean/std of the observations (SB3's VecNormalize formula)
state: true              # centralised critics read the global state; false: every agent's observation
