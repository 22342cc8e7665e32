"""Learned policies: rotation-invariant features, model folders (``meta.json`` + weights), residual RL,
imitation (expert rollouts, Minari, behaviour cloning), the SB3 training wrappers and BenchMARL actors.

See ``docs/ARCHITECTURE.md`` for the layers and which way dependencies point.
"""

from . import benchmarl_policy  # noqa: E402,F401 - registers the "benchmarl" kind of model_folders.POLICY_BUILDERS
