# BenchMARL task: rl_followers on a straight run among the obstacles of Scenario II
# (static ones in the followers' paths, a moving one crossing the left arm; robots
# sense each other), 20 s. Collisions are counted, not terminal, as in Scenario II.
# Fields: rise_formation_env.benchmarl_task.FormationTaskConfig.
scenario:
  base: rl_followers
  name: rl_followers_obstacles
  reference: {kind: constant, v: 5.0, omega: 0.0}
  termination: {on_collision: false}
  obstacles:
    robots_as_obstacles: true
    sensing_range: 5.0
    circles:
      - {center: [22.0, 2.3], radius: 0.6}
      - {center: [40.0, -3.9], radius: 0.7}
      - {center: [55.0, 8.0], radius: 0.5, path: [[55.0, 8.0], [55.0, 1.5]], speed: 0.5, path_mode: pingpong}
      - {center: [70.0, -12.0], radius: 0.5, velocity: [0.0, 0.6]}
max_steps: 1000          # 20 s at 20 ms
overrides: {}            # config overrides by dotted name, e.g. {noise: false}
alive_bonus: 1.0         # per agent and step: staying in formation beats diverging early
