"""alhat-mj: MuJoCo parafoil simulator and RL pipeline for autonomous landing hazard avoidance.

Importing the package registers the Gymnasium environment ``alhat_mj/ParafoilALHAT-v0``
(Gymnasium 1.x loads no entry-point plugins, so registration happens here).
"""

__version__ = "0.1.0"

import gymnasium as _gym

from .envs import ENV_ID

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="alhat_mj.envs:ParafoilALHATEnv")

__all__ = ["ENV_ID", "__version__"]
