"""hubopt: path planning for force-controlled robotic grinding of car-wheel (hub) faces.

Units throughout: mm, s, N, MPa, micrometres (um) of removal depth, r/min for the spindle, rad for angles.
"""
from .params import MoveParams, ProcessParams

__version__ = "0.1.0"
__all__ = ["ProcessParams", "MoveParams", "__version__"]
