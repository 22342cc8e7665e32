"""The benchmark: Table II metrics, ``evaluate``, the fused reference rollouts, sweeps over a process
pool or Ray, the obstacle stress suite and gain tuning.

See ``docs/ARCHITECTURE.md`` for the layers and which way dependencies point.
"""
