"""QP backends: each one solves the sub-problems of :mod:`hompc.qp`.

A backend is an object with a ``name``, a one-line ``capabilities`` string and
two methods:

* ``solve_level(prob: LevelProblem) -> (z, mu)``: one priority level, eq. (8);
* ``solve_weighted(prob: WeightedProblem) -> xi``: the weighted baseline.

Backends raise :class:`QPFailure` (or :class:`QPInfeasible`) with a plain
message; :mod:`hompc.hqp` adds the level and task names. Register a new
backend with :func:`register_backend`.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["QPFailure", "QPInfeasible", "get_backend", "register_backend", "available_backends"]


class QPFailure(Exception):
    """A backend could not solve its QP (message says why)."""


class QPInfeasible(QPFailure):
    """The QP's hard constraints cannot all hold."""


_FACTORIES: dict[str, Callable[[], object]] = {}
_INSTANCES: dict[str, object] = {}


def register_backend(name: str, factory: Callable[[], object]) -> None:
    """Make ``factory()`` available as ``backend=name``."""
    _FACTORIES[name] = factory
    _INSTANCES.pop(name, None)


def available_backends() -> list[str]:
    """Names accepted by ``backend=``."""
    return sorted(_FACTORIES)


def get_backend(name_or_backend):
    """Return the backend called ``name`` (or the object itself if not a string)."""
    if not isinstance(name_or_backend, str):
        return name_or_backend
    name = name_or_backend
    if name not in _FACTORIES:
        raise ValueError(f"unknown backend {name!r}; available: {', '.join(available_backends())}")
    if name not in _INSTANCES:
        _INSTANCES[name] = _FACTORIES[name]()
    return _INSTANCES[name]


def _lazy(module: str, cls: str) -> Callable[[], object]:
    """A factory that imports ``hompc.backends.<module>`` only when the backend is first used."""

    def factory():
        import importlib

        return getattr(importlib.import_module(f"hompc.backends.{module}"), cls)()

    return factory


for _name, _module, _cls in (
    ("quadprog", "quadprog_backend", "QuadprogBackend"),
    ("cvxpy", "cvxpy_backend", "CvxpyBackend"),
    ("daqp", "daqp_backend", "DaqpBackend"),
    ("proxsuite", "proxsuite_backend", "ProxsuiteBackend"),
    ("piqp", "piqp_backend", "PiqpBackend"),
    ("osqp", "osqp_backend", "OsqpBackend"),
    ("clarabel", "clarabel_backend", "ClarabelBackend"),
):
    register_backend(_name, _lazy(_module, _cls))
