"""The simulator: the plant's equations, formation, reference, obstacles, sensing, random streams, scenario
config and randomisation, the backends, the batched core and its compiled step kernel.

Depends on nothing else in the package.

See ``docs/ARCHITECTURE.md`` for the layers and which way dependencies point.
"""
