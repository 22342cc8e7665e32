"""The faces over the simulator core: PettingZoo ``ParallelEnv``/AEC, the batched vector env, the SB3
``VecEnv`` and single-agent Gymnasium env, TorchRL and BenchMARL, with their shared infos and built-in policy.

See ``docs/ARCHITECTURE.md`` for the layers and which way dependencies point.
"""
