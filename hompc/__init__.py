"""hompc: hierarchical (strict-priority) MPC for heterogeneous robot fleets.

Executable companion to De Benedittis, Garabini, Pallottino, "Managing
Conflicting Tasks in Heterogeneous Multi-Robot Systems Through Hierarchical
Optimization", IEEE RA-L 10(6), 2025.

The core API::

    from hompc import Task, Level, solve_hierarchical, solve_weighted   # eqs. (3)-(13)
    from hompc import HOMPC, Unicycle, Omnidirectional, simulate        # Section III-B
    from hompc.tasks import CollisionAvoidance, Goal, InputMinimisation  # Section IV
"""

from hompc.backends import available_backends, register_backend
from hompc.errors import HompcError, InfeasibleError, SolverError, TaskError
from hompc.hqp import (
    HierarchicalSolution,
    LevelReport,
    TaskReport,
    WeightedSolution,
    null_space,
    solve_hierarchical,
    solve_weighted,
)
from hompc.models import Omnidirectional, RobotModel, Unicycle
from hompc.mpc import HOMPC, TaskLevel
from hompc.sim import simulate
from hompc.task import Level, Task

__version__ = "0.1.0"

__all__ = [
    "Task",
    "Level",
    "solve_hierarchical",
    "solve_weighted",
    "null_space",
    "HierarchicalSolution",
    "LevelReport",
    "WeightedSolution",
    "TaskReport",
    "HompcError",
    "TaskError",
    "SolverError",
    "InfeasibleError",
    "available_backends",
    "register_backend",
    # HO-MPC layer (Section III-B): robot models, the controller, closed-loop simulation
    "RobotModel",
    "Unicycle",
    "Omnidirectional",
    "HOMPC",
    "TaskLevel",
    "simulate",
]
