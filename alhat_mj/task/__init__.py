"""The hazard-avoidance landing task (paper section III, eqs. 14–22), built on the flight model.

``config.TaskConfig`` holds every task parameter; ``scene`` adds the hazards and the agent
camera to the flight model's MJCF; ``hazards``, ``observation`` and ``reward`` are the ellipse
field, the eq. 16 frames and eqs. 18–22; ``suite.parafoil`` is the dm_control task (episode
logic) and ``envs`` its Gymnasium wrapper; ``seeds`` names the test, validation and
demonstration seeds.  Imports the physics only.
"""

from .config import BACKENDS, CONDITIONS, OUTCOMES, TaskConfig
from .envs import ENV_ID, ParafoilALHATEnv

__all__ = ["TaskConfig", "BACKENDS", "CONDITIONS", "OUTCOMES", "ENV_ID", "ParafoilALHATEnv"]
