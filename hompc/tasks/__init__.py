"""The tasks of Section IV, one module per family.

Each task turns the linearisation point of one MPC step into rows of eq. (3)
(:class:`hompc.Task`): see :mod:`hompc.tasks.base` for the shared robot / step
selection.
"""

from hompc.tasks.base import FleetTask
from hompc.tasks.centroid import CentroidVelocity
from hompc.tasks.collision import CollisionAvoidance, ObstacleAvoidance
from hompc.tasks.coverage import Coverage
from hompc.tasks.dynamics import Dynamics
from hompc.tasks.formation import Formation
from hompc.tasks.goal import Goal, StateGoal
from hompc.tasks.inputs import InputMinimisation
from hompc.tasks.limits import InputLimits, InputRateLimits

__all__ = [
    "FleetTask",
    "Dynamics",
    "InputLimits",
    "InputRateLimits",
    "ObstacleAvoidance",
    "CollisionAvoidance",
    "Goal",
    "StateGoal",
    "Coverage",
    "Formation",
    "InputMinimisation",
    "CentroidVelocity",
]
