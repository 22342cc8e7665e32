"""An SB3 model as a rise-formation-env policy (moved into the package:
:class:`rise_formation_env.learning.model_folders.SB3Policy`; kept here for old imports)."""

from rise_formation_env.learning.model_folders import SB3Policy

__all__ = ["SB3Policy"]
