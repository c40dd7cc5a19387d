"""Robot models: discretisation, Jacobians against finite differences, batching, plant."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from hompc.errors import TaskError
from hompc.models import Omnidirectional, RobotModel, Unicycle
from hompc.mpc import HOMPC
from hompc.sim import simulate
from hompc.tasks import Goal, InputMinimisation

DT = 0.1
MODELS = {
    "unicycle-euler": lambda: Unicycle(),
    "unicycle-midpoint": lambda: Unicycle(discretisation="midpoint"),
    "omnidirectional": lambda: Omnidirectional(),
}


def _random_point(model: RobotModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-3, 3, model.n_states), rng.uniform(-2, 2, model.n_inputs)


def _fd_jacobians(model: RobotModel, s, u, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    A = np.column_stack(
        [(model.discrete(s + eps * e, u, DT) - model.discrete(s - eps * e, u, DT)) / (2 * eps) for e in np.eye(s.size)]
    )
    B = np.column_stack(
        [(model.discrete(s, u + eps * e, DT) - model.discrete(s, u - eps * e, DT)) / (2 * eps) for e in np.eye(u.size)]
    )
    return A, B


def test_euler_unicycle_step_is_eq_16():
    """The default unicycle step is forward Euler, eq. (16)."""
    s, u = np.array([1.0, -2.0, 0.7]), np.array([2.0, 0.5])
    expected = s + DT * np.array([u[0] * np.cos(s[2]), u[0] * np.sin(s[2]), u[1]])
    np.testing.assert_allclose(Unicycle().discrete(s, u, DT), expected, atol=1e-14)


def test_midpoint_unicycle_uses_the_mid_point_heading():
    """The mid-point option advances the position along theta + dt omega / 2."""
    s, u = np.array([1.0, -2.0, 0.7]), np.array([2.0, 0.5])
    heading = s[2] + DT * u[1] / 2
    expected = s + DT * np.array([u[0] * np.cos(heading), u[0] * np.sin(heading), u[1]])
    np.testing.assert_allclose(Unicycle(discretisation="midpoint").discrete(s, u, DT), expected, atol=1e-14)


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_jacobians_match_finite_differences(kind):
    """A = dF/ds and B = dF/du of eq. (2) agree with central differences of the discrete step."""
    model = MODELS[kind]()
    rng = np.random.default_rng(1)
    for _ in range(5):
        s, u = _random_point(model, rng)
        A, B = model.jacobians(s, u, DT)
        A_fd, B_fd = _fd_jacobians(model, s, u)
        np.testing.assert_allclose(A, A_fd, atol=1e-8)
        np.testing.assert_allclose(B, B_fd, atol=1e-8)


def test_euler_jacobians_are_identity_plus_dt_times_the_continuous_ones():
    """For Euler, A = I + dt df/ds and B = dt df/du (the erratum on eq. 2)."""
    model = Unicycle()
    s, u = np.array([0.3, 0.1, 1.2]), np.array([1.5, -0.4])
    eps = 1e-6
    dfds = np.column_stack(
        [(model.continuous(s + eps * e, u) - model.continuous(s - eps * e, u)) / (2 * eps) for e in np.eye(3)]
    )
    dfdu = np.column_stack(
        [(model.continuous(s, u + eps * e) - model.continuous(s, u - eps * e)) / (2 * eps) for e in np.eye(2)]
    )
    A, B = model.jacobians(s, u, DT)
    np.testing.assert_allclose(A, np.eye(3) + DT * dfds, atol=1e-9)
    np.testing.assert_allclose(B, DT * dfdu, atol=1e-9)


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_velocity_jacobians_match_finite_differences(kind):
    """The planar velocity f(s, u)[position] and its Jacobians agree with finite differences."""
    model = MODELS[kind]()
    rng = np.random.default_rng(2)
    s, u = _random_point(model, rng)
    out = model.linearise_rollout(s[None], u[None, None], DT)
    np.testing.assert_allclose(out["velocity"][0, 0], model.continuous(s, u)[:2], atol=1e-12)
    eps = 1e-6
    Vs = np.column_stack(
        [(model.velocity(s + eps * e, u) - model.velocity(s - eps * e, u)) / (2 * eps) for e in np.eye(s.size)]
    )
    Vu = np.column_stack(
        [(model.velocity(s, u + eps * e) - model.velocity(s, u - eps * e)) / (2 * eps) for e in np.eye(u.size)]
    )
    np.testing.assert_allclose(out["velocity_ds"][0, 0], Vs, atol=1e-8)
    np.testing.assert_allclose(out["velocity_du"][0, 0], Vu, atol=1e-8)


def test_one_mapped_call_equals_robot_by_robot_evaluation():
    """The vectorised rollout and linearisation over m robots equals m single evaluations."""
    model = Unicycle()
    rng = np.random.default_rng(3)
    m, nc = 4, 5
    s0 = rng.uniform(-2, 2, (m, 3))
    U = rng.uniform(-1, 1, (m, nc, 2))
    out = model.linearise_rollout(s0, U, DT)
    for a in range(m):
        S = model.rollout(s0[a], U[a], DT)
        np.testing.assert_allclose(out["states"][a], S, atol=1e-13)
        for k in range(nc):
            A, B = model.jacobians(S[k], U[a, k], DT)
            np.testing.assert_allclose(out["A"][a, k], A, atol=1e-13)
            np.testing.assert_allclose(out["B"][a, k], B, atol=1e-13)
    np.testing.assert_allclose(out["next_states"], out["states"][:, 1:], atol=1e-13)


def test_linearising_along_a_given_nominal_reports_the_shooting_defects():
    """Along an arbitrary nominal, next_states = F(s_bar_k, u_bar_k), not s_bar_{k+1}."""
    model = Unicycle()
    rng = np.random.default_rng(4)
    S = rng.uniform(-1, 1, (2, 4, 3))
    U = rng.uniform(-1, 1, (2, 3, 2))
    out = model.linearise_along(S, U, DT)
    for a in range(2):
        for k in range(3):
            np.testing.assert_allclose(out["next_states"][a, k], model.discrete(S[a, k], U[a, k], DT), atol=1e-13)


def test_robots_of_one_type_share_their_casadi_functions():
    """Two Unicycle() instances share one set of functions, so a fleet is linearised per type."""
    assert Unicycle().group_key == Unicycle().group_key
    assert Unicycle().functions is Unicycle().functions
    assert Unicycle().group_key != Unicycle(discretisation="midpoint").group_key
    assert Unicycle().group_key != Omnidirectional().group_key


def test_plant_integrates_the_continuous_model_with_substeps():
    """One plant sub-step is the Euler model; more sub-steps approach the exact unicycle arc."""
    model = Unicycle()
    s, u = np.array([0.0, 0.0, 0.2]), np.array([2.0, 1.0])
    np.testing.assert_allclose(model.plant_step(s, u, DT, substeps=1)[0], model.discrete(s, u, DT), atol=1e-14)
    th1 = s[2] + u[1] * DT
    exact = np.array([u[0] / u[1] * (np.sin(th1) - np.sin(s[2])), -u[0] / u[1] * (np.cos(th1) - np.cos(s[2])), th1])
    err = [np.linalg.norm(model.plant_step(s, u, DT, substeps=n)[0] - exact) for n in (1, 10, 100)]
    assert err[0] > err[1] > err[2]
    np.testing.assert_allclose(err[0] / err[1], 10, rtol=0.05)  # forward Euler: first order in the sub-step


def test_a_custom_model_needs_only_a_casadi_function():
    """A user model (here a double integrator with speed states) is a casadi.Function plus limits."""
    s, u = ca.SX.sym("s", 4), ca.SX.sym("u", 2)
    f = ca.Function("double_integrator", [s, u], [ca.vertcat(s[2], s[3], u[0], u[1])])
    model = RobotModel(f, name="double integrator", state_names=("x", "y", "vx", "vy"), input_min=-1, input_max=1)
    assert model.n_states == 4 and model.n_inputs == 2 and model.position == (0, 1)
    np.testing.assert_allclose(model.input_max, [1.0, 1.0])
    A, B = model.jacobians(np.zeros(4), np.zeros(2), DT)
    np.testing.assert_allclose(A, np.eye(4) + DT * np.eye(4, k=2))
    # and it drives in a mixed fleet with the built-in tasks, nothing else to change
    fleet = [model, Unicycle()]
    mpc = HOMPC(fleet, [Goal([[2.0, 1.0], [-2.0, 0.0]]), InputMinimisation()])
    res = simulate(mpc, [np.zeros(4), np.array([0.0, 0.0, np.pi])], 10.0, progress=False)
    np.testing.assert_allclose(res.positions[-1], [[2.0, 1.0], [-2.0, 0.0]], atol=0.02)


def test_default_limits_are_those_of_the_authors():
    """Unicycle |v| <= 5, |omega| <= 1, rates 0.95 / 0.9 per step; omni |v| <= 5, rates 0.95 / 0.9."""
    uni, omni = Unicycle(), Omnidirectional()
    np.testing.assert_allclose(uni.input_max, [5, 1])
    np.testing.assert_allclose(uni.rate_max, [0.95, 0.9])
    np.testing.assert_allclose(omni.input_min, [-5, -5])
    np.testing.assert_allclose(omni.rate_min, [-0.95, -0.9])


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: RobotModel("f"), "casadi.Function"),
        (lambda: Unicycle(discretisation="rk9"), "unknown discretisation"),
        (lambda: Unicycle(input_max=(1.0, 2.0, 3.0)), "needs 2 entries"),
        (lambda: Unicycle(input_min=(2.0, 0.0), input_max=(1.0, 1.0)), "min > max"),
        (lambda: RobotModel(Unicycle().functions.continuous, state_names=("x",)), "state names"),
        (lambda: RobotModel(Unicycle().functions.continuous, position=(0, 5)), "position"),
    ],
)
def test_bad_models_raise_clear_errors(make, message):
    """A malformed model definition raises TaskError naming the problem."""
    with pytest.raises(TaskError, match=message):
        make()


def _affine_models():
    s, u = ca.SX.sym("s", 4), ca.SX.sym("u", 2)
    drag = ca.Function("drag", [s, u], [ca.vertcat(s[2], s[3], u[0] - 0.1 * s[2], u[1] + 0.3)])
    return {
        "omnidirectional": Omnidirectional(),
        "double integrator, drag, mid-point": RobotModel(drag, name="drag", discretisation="midpoint"),
        "no position": RobotModel(drag, name="blind", position=None),
    }


@pytest.mark.parametrize("name", list(_affine_models()))
@pytest.mark.parametrize("kind", ["rollout", "along"])
def test_affine_models_are_linearised_in_numpy_as_casadi_would(name, kind):
    """Affine dynamics are detected; the numpy rollout and linearisation equal the CasADi evaluation."""
    from hompc.linearisation import _linearise

    model = _affine_models()[name]
    fns = model.functions
    assert fns.affine and not Unicycle().functions.affine
    rng = np.random.default_rng(7)
    m, nc, ns = 3, 5, model.n_states
    states = rng.normal(size=(m, ns) if kind == "rollout" else (m, nc + 1, ns))
    U = rng.normal(size=(m, nc, model.n_inputs))
    fast = _linearise(model, kind, states, U, DT)
    fns.affine = False
    try:
        ref = _linearise(model, kind, states, U, DT)
    finally:
        fns.affine = True
    assert fast.keys() == ref.keys()
    for key in ref:
        assert fast[key].shape == ref[key].shape, key
        np.testing.assert_allclose(fast[key], ref[key], rtol=0, atol=1e-14, err_msg=key)
