"""The flight model: the paper's 9-degree-of-freedom parafoil–payload dynamics in MuJoCo.

Parameters (``params``), aerodynamics (``aerodynamics``, eqs. 7–8) and apparent mass
(``apparent_mass``) are plain functions of validated dataclasses; ``model`` builds the MJCF with
them, ``dynamics`` is the passive callback that applies them each integrator stage (installed
through ``callbacks``), ``flight.FlightModel`` steps and reads the model, and ``reference`` is an
independent implementation of the paper's eq. 4 that checks it.  Frames and units: the
``flight`` module docstring.  Nothing here imports the task or the learning.
"""

from .flight import FlightModel
from .model import FlightConfig, SimulationDivergedError
from .params import AeroCoefficients, ParafoilParams
from .reference import ReferenceModel

__all__ = ["FlightModel", "FlightConfig", "SimulationDivergedError", "ParafoilParams",
           "AeroCoefficients", "ReferenceModel"]
