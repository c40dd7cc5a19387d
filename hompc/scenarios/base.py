"""What every scenario of Section V shares: options, results, KPIs on disk.

A scenario is data (its parameters, a frozen dataclass) plus a function that
builds the fleet, the tasks and the priorities from them and runs the closed
loop. :class:`ScenarioResult` carries the run, the KPIs and the timing, and
writes ``result.json`` (scenario, options, ``kpis``, ``timing``) with the
trajectory beside it (``trajectory.npz``).
"""

from __future__ import annotations

import json
import math
import platform
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path

import numpy as np

from hompc.errors import TaskError
from hompc.sim import SimulationResult

__all__ = [
    "Option",
    "METHOD",
    "FORMULATIONS",
    "FORMULATION",
    "check_formulation",
    "model_levels",
    "Scenario",
    "ScenarioResult",
    "time_to_reach",
    "jsonable",
]


@dataclass(frozen=True)
class Option:
    """A command-line option of a scenario: its default and allowed values."""

    name: str
    default: object
    choices: tuple = ()
    kind: type = str
    help: str = ""

    def parse(self, value, scenario: str):
        """Check and convert ``value``; raise ``TaskError`` naming the scenario and the choices."""
        if value is None:
            return self.default
        try:
            value = self.kind(value)
        except (TypeError, ValueError):
            raise TaskError(
                f"scenario {scenario!r}: option {self.name!r} needs a {self.kind.__name__}, got {value!r}"
            ) from None
        if self.kind is float and not math.isfinite(value):
            raise TaskError(f"scenario {scenario!r}: option {self.name!r} must be finite, got {value!r}")
        if self.choices and value not in self.choices:
            raise TaskError(
                f"scenario {scenario!r}: {self.name} {value!r} is not one of {', '.join(map(str, self.choices))}"
            )
        return value


#: The option every scenario has, strict priorities (``hierarchical``) or the ``weighted`` baseline.
METHOD = Option("method", "hierarchical", ("hierarchical", "weighted"), help="strict priorities or one weighted QP")

#: The values of the ``formulation`` option of every Section V scenario.
#:
#: * ``paper`` (default): the equations as the paper prints them (task rows on the
#:   planned states, eqs. 21 and 24; Euler model, eq. 16) and the project's
#:   choices where the paper is silent.
#: * ``authors``: what the authors' public code does differently and what changes a
#:   run: task rows on the one-step prediction ``F(s_j, u_{j-1})`` (``rows="lookahead"``,
#:   :mod:`hompc.tasks.goal`), the mid-point unicycle model, the first rate step free,
#:   and the scenario's own details (each scenario module lists them).
FORMULATIONS = ("paper", "authors")
#: The option ``formulation`` of every Section V scenario, one of :data:`FORMULATIONS` (default ``paper``).
FORMULATION = Option(
    "formulation",
    "paper",
    FORMULATIONS,
    help="paper: the equations as printed; authors: as the authors' code (lookahead rows, mid-point model, ...)",
)


def model_levels(tie_first_rate: bool, limit_weight: float = math.inf) -> list:
    """The three model levels (dynamics, input limits, rate limits) for ``HOMPC(..., model_tasks=False)``.

    Same tasks and order as the MPC's own model levels; in weighted mode the
    dynamics stay hard and the two limit levels weigh ``limit_weight`` (the
    authors' scripts give them 100, i.e. soft; ``inf`` = hard, as the MPC does).
    """
    from hompc.mpc import TaskLevel
    from hompc.tasks import Dynamics, InputLimits, InputRateLimits

    return [
        TaskLevel((Dynamics(),), weight=math.inf),
        TaskLevel((InputLimits(),), weight=limit_weight),
        TaskLevel((InputRateLimits(tie_first=tie_first_rate),), weight=limit_weight),
    ]


def check_formulation(value, scenario: str) -> str:
    """``value`` if it is one of :data:`FORMULATIONS`; a ``TaskError`` naming the scenario and the choices otherwise."""
    if not isinstance(value, str) or value not in FORMULATIONS:
        raise TaskError(
            f"scenario {scenario!r}: formulation {value!r} is not one of {', '.join(FORMULATIONS)} "
            "(paper: the equations as printed; authors: as the authors' code writes them)"
        )
    return value


@dataclass(frozen=True)
class Scenario:
    """A scenario of Section V: name, where it is in the paper, its options, how to run it."""

    name: str
    section: str
    summary: str
    options: tuple[Option, ...]
    runner: Callable[..., ScenarioResult] = field(repr=False)

    def resolve(self, **given) -> dict:
        """Defaults filled in, values checked; unknown options are an error."""
        known = {o.name: o for o in self.options}
        unknown = sorted(k for k, v in given.items() if k not in known and v is not None)
        if unknown:
            raise TaskError(
                f"scenario {self.name!r} has no option {', '.join(unknown)}; options: {', '.join(known) or 'none'}"
            )
        return {name: opt.parse(given.get(name), self.name) for name, opt in known.items()}

    def run(self, **options) -> ScenarioResult:
        """Run the scenario with the given options (others at their defaults)."""
        return self.runner(**self.resolve(**options))


def jsonable(value):
    """Convert numpy values, dataclasses and tuples to plain JSON types."""
    if is_dataclass(value) and not isinstance(value, type):
        return jsonable(asdict(value))
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


@dataclass
class ScenarioResult:
    """One run of a scenario.

    Attributes:
        scenario: the scenario's name.
        options: the resolved options (method, kappa, fleet, order, ...).
        parameters: the scenario's parameters (a dataclass).
        sim: the closed-loop run.
        kpis: the scenario's KPIs (only those that apply).
        extras: scenario data the figures need (goals, obstacles, stations...).
    """

    scenario: str
    options: dict
    parameters: object
    sim: SimulationResult = field(repr=False)
    kpis: dict
    extras: dict = field(default_factory=dict, repr=False)

    @property
    def timing(self) -> dict:
        """Whole-run ``setup_s`` (measured state to QP data), ``solve_s`` and ``steps``."""
        return {
            "setup_s": float(np.sum(self.sim.setup_time)),
            "solve_s": float(np.sum(self.sim.solve_time)),
            "steps": int(self.sim.n_steps),
            "setup_median_ms": 1e3 * float(np.median(self.sim.setup_time)),
            "solve_median_ms": 1e3 * float(np.median(self.sim.solve_time)),
        }

    def summary(self) -> str:
        """A few lines for the terminal."""
        opts = ", ".join(f"{k}={v}" for k, v in self.options.items())
        lines = [f"{self.scenario} ({opts})"]
        for k, v in self.kpis.items():
            if isinstance(v, float):
                lines.append(f"  {k:34s} {v:.4g}")
            else:
                lines.append(f"  {k:34s} {jsonable(v)}")
        t = self.timing
        lines.append(
            f"  timing: setup {t['setup_s']:.3f} s, solve {t['solve_s']:.3f} s over {t['steps']} steps "
            f"(median {t['setup_median_ms']:.2f} + {t['solve_median_ms']:.2f} ms per step)"
        )
        return "\n".join(lines)

    def to_json(self) -> dict:
        return jsonable(
            {
                "scenario": self.scenario,
                "options": self.options,
                "parameters": self.parameters,
                "kpis": self.kpis,
                "timing": self.timing,
                "events": [asdict(e) for e in self.sim.events],
                "machine": {"python": platform.python_version(), "platform": platform.platform()},
            }
        )

    def save(self, out: str | Path) -> list[Path]:
        """Write ``out/result.json`` and ``out/trajectory.npz``; return both paths."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        res = out / "result.json"
        res.write_text(json.dumps(self.to_json(), indent=2, sort_keys=False) + "\n")
        traj = out / "trajectory.npz"
        arrays = {"times": self.sim.times}
        for i, (s, u) in enumerate(zip(self.sim.states, self.sim.inputs)):
            arrays[f"states_{i}"] = s
            arrays[f"inputs_{i}"] = u
        for name, sig in self.sim.signals.items():
            arrays[f"signal_{name}"] = sig
        np.savez_compressed(traj, **arrays)
        return [res, traj]


def time_to_reach(times: np.ndarray, distance: np.ndarray, radius: float = 1.0) -> float:
    """First time ``distance`` drops below ``radius``, interpolated linearly between samples (NaN if never)."""
    below = np.flatnonzero(distance < radius)
    if below.size == 0:
        return math.nan
    k = int(below[0])
    if k == 0:
        return float(times[0])
    d0, d1 = distance[k - 1], distance[k]
    return float(times[k - 1] + (d0 - radius) / (d0 - d1) * (times[k] - times[k - 1]))
