"""The scenarios of Section V, each as data plus one function that runs it.

======================  =========  =====================================================================
name                    section    options
======================  =========  =====================================================================
``conflicting-goals``   V-A1       method, kappa
``multiple-tasks``      V-A2       method, kappa, sigma
``coverage-charging``   V-B1       method, fleet (``6u``, ``4u2o``), switch
``formation-centroid``  V-B2       method, order (``formation-first``, ``centroid-first``)
``circle-swap``         beyond     method, robots, fleet (``omni``, ``mixed``), seed, kappa, goal_order
======================  =========  =====================================================================

``run(name, **options)`` returns a :class:`~hompc.scenarios.base.ScenarioResult`.
"""

from __future__ import annotations

from hompc.errors import TaskError
from hompc.scenarios.base import Option, Scenario, ScenarioResult

__all__ = ["SCENARIOS", "register", "get", "run", "Option", "Scenario", "ScenarioResult"]

#: Every registered scenario by name (the built-in ones are loaded by :func:`get`).
SCENARIOS: dict[str, Scenario] = {}


def register(scenario: Scenario) -> Scenario:
    """Add a scenario to the registry (used by each scenario module)."""
    SCENARIOS[scenario.name] = scenario
    return scenario


def get(name: str) -> Scenario:
    """The scenario called ``name``; a ``TaskError`` lists the known names otherwise."""
    _load()
    if name not in SCENARIOS:
        raise TaskError(f"unknown scenario {name!r}; known: {', '.join(sorted(SCENARIOS))}")
    return SCENARIOS[name]


def run(name: str, **options) -> ScenarioResult:
    """Run scenario ``name`` with ``options`` (method, kappa, fleet, order, ...)."""
    return get(name).run(**options)


def _load() -> None:
    import importlib

    for module in ("conflicting_goals", "multiple_tasks", "coverage_charging", "formation_centroid", "circle_swap"):
        try:
            importlib.import_module(f"hompc.scenarios.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"hompc.scenarios.{module}":
                raise
