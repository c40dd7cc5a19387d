"""The code of the book page "Your own fleet" runs, in order, and does what the page says.

The ```python blocks of ``book/your-own-fleet.md`` are executed one after another in one
namespace, as a reader would paste them. After each block a check of this file looks at what the
block built: the new robot model, the mixed fleet reaching its goals, the new task's rows and its
effect in a hierarchy, the new scenario in the registry and its KPIs. A block added to the page
without a check here fails the first test.
"""

from __future__ import annotations

import json
import re
import sys
import types
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hompc import HOMPC, RobotModel, TaskError
from hompc import scenarios as registry
from hompc.tasks import FleetTask

PAGE = Path(__file__).resolve().parents[1] / "book" / "your-own-fleet.md"


def page_blocks() -> list[str]:
    """The page's ```python blocks, in order."""
    return re.findall(r"^```python\n(.*?)^```$", PAGE.read_text(), flags=re.S | re.M)


def check_model(ns, tmp_path) -> None:
    """Block 1: a RobotModel with the bicycle's vector field, names and limits."""
    bike = ns["bicycle"]
    assert isinstance(bike, RobotModel)
    assert (bike.n_states, bike.n_inputs, bike.position) == (3, 2, (0, 1))
    assert bike.state_names == ("x", "y", "theta") and bike.input_names == ("v", "delta")
    theta, v, delta = 0.3, 1.5, 0.2
    expected = [v * np.cos(theta), v * np.sin(theta), v * np.tan(delta) / 0.5]
    np.testing.assert_allclose(bike.continuous([1.0, 2.0, theta], [v, delta]), expected, rtol=1e-12)
    np.testing.assert_array_equal(bike.input_max, [2.0, 0.5])
    np.testing.assert_array_equal(bike.rate_min, [-0.3, -0.1])


def check_mixed_fleet(ns, tmp_path) -> None:
    """Block 2: the bicycle and the unicycle reach their goals; the bicycle's limits held."""
    run = ns["run"]
    np.testing.assert_allclose(run.positions[-1], [[5.0, 3.0], [-4.0, 2.0]], atol=0.05)
    u = run.inputs[0]  # the bicycle's applied (v, delta)
    assert np.all(np.abs(u) <= np.array([2.0, 0.5]) + 1e-6)
    steps = np.diff(np.vstack([np.zeros(2), u]), axis=0)  # from rest, per control step
    assert np.all(np.abs(steps) <= np.array([0.3, 0.1]) + 1e-6)
    assert np.abs(u[:, 1]).max() > 0.05  # it did steer
    assert run.level_names[0][:3] == ("dynamics", "input limits", "input rate limits")


def check_task_class(ns, tmp_path) -> None:
    """Block 3: StayBelow is a FleetTask that refuses a robot without a planar position."""
    cls = ns["StayBelow"]
    assert issubclass(cls, FleetTask)
    s, u = ca.SX.sym("s", 1), ca.SX.sym("u", 1)
    no_position = RobotModel(ca.Function("line", [s, u], [u]), name="line", position=None)
    with pytest.raises(TaskError, match="no planar position"):
        HOMPC([no_position], [cls(1.0)])


def check_task_use(ns, tmp_path) -> None:
    """Block 4: one inequality row per robot and step on y; the line holds, the goals below it are met."""
    rows, mpc, run = ns["rows"], ns["mpc"], ns["run"]
    layout = mpc.layout
    assert rows.n_eq == 0 and rows.C.shape == (8, layout.n) and rows.d.shape == (8,)
    y_cols = [layout.state_column(i, k, 1) for i in range(2) for k in range(1, 5)]
    expected = np.zeros((8, layout.n))
    expected[np.arange(8), y_cols] = 1.0
    np.testing.assert_array_equal(rows.C, expected)
    np.testing.assert_allclose(rows.d, 1.0)  # both robots at rest on y = 0: y~ <= 1 - 0
    y = run.positions[:, :, 1]
    assert y[:, 0].max() <= 1.0 + 0.01  # the plant's Euler sub-steps may pass the line by a hair
    np.testing.assert_allclose(run.positions[-1, 0], [6.0, 1.0], atol=0.02)  # stopped below its goal (6, 4)
    np.testing.assert_allclose(run.positions[-1, 1], [-6.0, -2.0], atol=0.05)


def check_scenario_registered(ns, tmp_path) -> None:
    """Block 5: the scenario is in the registry with its options, checked before it runs."""
    scenario = registry.get("ceiling")
    assert registry.SCENARIOS["ceiling"] is scenario
    assert scenario.resolve() == {"method": "hierarchical", "kappa": 10.0}
    with pytest.raises(TaskError, match="not one of"):
        registry.run("ceiling", method="fastest")
    with pytest.raises(TaskError, match="no option"):
        registry.run("ceiling", horizon=8)


def check_scenario_runs(ns, tmp_path) -> None:
    """Block 6: the hierarchy keeps the line, the weighted QP gives part of it up; results save."""
    strict, weighted = ns["strict"], ns["weighted"]
    assert strict.options == {"method": "hierarchical", "kappa": 10.0}
    assert weighted.options == {"method": "weighted", "kappa": 10.0}
    assert strict.kpis["overshoot_m"] < 0.01
    # weighted equilibrium: min (y - 1)^2 + (y - 4)^2 / kappa^2 gives y = 1.03 for kappa = 10
    assert 0.02 < weighted.kpis["overshoot_m"] < 0.06
    for result in (strict, weighted):
        assert abs(result.kpis["final_x_m"] - 6.0) < 0.05
    paths = strict.save(tmp_path / "ceiling")
    saved = json.loads(paths[0].read_text())
    assert saved["scenario"] == "ceiling" and saved["kpis"] == pytest.approx(strict.kpis)


CHECKS = [
    check_model,
    check_mixed_fleet,
    check_task_class,
    check_task_use,
    check_scenario_registered,
    check_scenario_runs,
]


def test_every_block_has_a_check():
    assert len(page_blocks()) == len(CHECKS)


def test_page_code_runs_and_does_what_it_says(tmp_path, monkeypatch):
    # the blocks run as the body of one module, as if pasted into a fresh session
    module = types.ModuleType("your_own_fleet")
    monkeypatch.setitem(sys.modules, module.__name__, module)
    try:
        for number, (code, check) in enumerate(zip(page_blocks(), CHECKS), start=1):
            # dont_inherit: not this file's `from __future__ import annotations`
            exec(compile(code, f"{PAGE.name}, block {number}", "exec", dont_inherit=True), module.__dict__)
            check(module.__dict__, tmp_path)
    finally:
        registry.SCENARIOS.pop("ceiling", None)  # the page registers it; leave the registry as found
