"""Robot models of Section II-A as CasADi functions, and their discretisation.

A model is a continuous vector field ``s_dot = f(s, u)`` (eq. 1) given as a
``casadi.Function`` with two column-vector inputs, plus the robot's limits.
From ``f`` the module derives, once per model and cached:

* the discrete step ``s_{k+1} = F(s_k, u_k, dt)``: forward Euler
  ``F = s + dt f(s, u)`` (eq. 16, the default) or the explicit mid-point rule
  ``F = s + dt f(s + dt/2 f(s, u), u)``, which for the unicycle is the
  mid-point-heading model ``x+ = x + dt v cos(theta + dt omega / 2)`` of the
  authors' code (see the reproduction notes);
* the Jacobians of eq. (2), ``A = dF/ds`` and ``B = dF/du`` (for Euler
  ``A = I + dt df/ds``, ``B = dt df/du``), from CasADi's algorithmic
  differentiation;
* the planar velocity ``v = f(s, u)[position]`` and its Jacobians, used by the
  centroid-velocity task;
* the plant: ``substeps`` forward-Euler steps of ``f`` over one control period.

Every ``casadi.Function`` is built once per model (and per horizon / fleet
size for the mapped versions) and evaluated for all robots of one type over
the whole horizon with a single ``Function.map`` call.

A new robot type needs nothing but its vector field::

    s, u = casadi.SX.sym("s", 4), casadi.SX.sym("u", 2)
    f = casadi.Function("car", [s, u], [casadi.vertcat(s[3] * casadi.cos(s[2]), ...)])
    car = RobotModel(f, name="car", state_names=("x", "y", "theta", "v"), input_max=(1.0, 0.5))
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from functools import cache

import casadi as ca
import numpy as np

from hompc.errors import TaskError

__all__ = ["RobotModel", "Unicycle", "Omnidirectional", "DISCRETISATIONS", "DenseEvaluator"]

#: The built-in discretisations, the string values of ``RobotModel(..., discretisation=...)``.
DISCRETISATIONS = ("euler", "midpoint")


class DenseEvaluator:
    """A ``casadi.Function`` with dense inputs and one dense output, evaluated through its buffer.

    ``Function.__call__`` converts every argument to a ``casadi.DM`` and the result back, some
    30 us per call; the function's buffer (``Function.buffer()``) evaluates into arrays it was
    given once, about 1 us for the small mapped functions of a step. Same function, same
    numbers: the buffer runs the same evaluation. Calls are serialised by a lock (the
    buffer's arrays are shared).

    Arguments are given flat in CasADi's column-major order (for an ``(r, c)`` input, the
    C-order ravel of its ``(c, r)`` transpose); the result is the output's ``nnz`` entries in
    the same order, a fresh array.
    """

    def __init__(self, fun: ca.Function) -> None:
        for k in range(fun.n_in()):
            if not fun.sparsity_in(k).is_dense():
                raise TaskError(f"function {fun.name()!r}: input {k} is not dense")
        if fun.n_out() != 1 or not fun.sparsity_out(0).is_dense():
            raise TaskError(f"function {fun.name()!r}: expected one dense output")
        self.function = fun
        self._buffer, self._eval = fun.buffer()
        self._args = [np.zeros(fun.nnz_in(k)) for k in range(fun.n_in())]
        self._res = np.zeros(fun.nnz_out(0))
        for k, arr in enumerate(self._args):
            self._buffer.set_arg(k, memoryview(arr))
        self._buffer.set_res(0, memoryview(self._res))
        self._lock = threading.Lock()

    def __call__(self, *args) -> np.ndarray:
        with self._lock:
            for dst, src in zip(self._args, args, strict=True):
                dst[...] = src
            self._eval()
            return self._res.copy()


class _ModelFunctions:
    """The CasADi functions derived from one vector field and one discretisation.

    Shared by every model instance with the same ``dynamics`` object and
    discretisation, so the robots of one type form one vectorised group.
    """

    def __init__(self, dynamics: ca.Function, discretisation: str | ca.Function, position) -> None:
        # Keep both objects alive: the cache key uses their ids.
        self.dynamics = dynamics
        self.discretisation = discretisation
        ns, nu = dynamics.size1_in(0), dynamics.size1_in(1)
        self.ns, self.nu = ns, nu
        s, u, dt = ca.SX.sym("s", ns), ca.SX.sym("u", nu), ca.SX.sym("dt")
        f = dynamics(s, u)
        if isinstance(discretisation, ca.Function):
            s_next = discretisation(s, u, dt)
        elif discretisation == "euler":
            s_next = s + dt * f
        else:  # "midpoint"
            s_next = s + dt * dynamics(s + 0.5 * dt * f, u)
        pos = list(position) if position is not None else []
        vel = f[pos] if pos else ca.SX(0, 1)
        self.continuous = ca.Function("f", [s, u], [f], ["s", "u"], ["s_dot"])
        self.step = ca.Function("F", [s, u, dt], [s_next], ["s", "u", "dt"], ["s_next"])
        self.linearise = ca.Function(
            "lin",
            [s, u, dt],
            [s_next, ca.jacobian(s_next, s), ca.jacobian(s_next, u), vel, ca.jacobian(vel, s), ca.jacobian(vel, u)],
            ["s", "u", "dt"],
            ["s_next", "A", "B", "v", "v_s", "v_u"],
        )
        self._cache: dict[tuple, ca.Function] = {}
        # Affine dynamics (e.g. the omnidirectional robot): the Jacobians do not depend on
        # (s, u), so the rollout and its linearisation are a few matrix products in numpy.
        su = ca.vertcat(s, u)
        self.affine = not ca.depends_on(ca.jacobian(ca.vertcat(s_next, vel), su), su)
        self._affine_terms: dict[float, tuple[np.ndarray, ...]] = {}
        self._affine_views: dict[tuple, tuple[np.ndarray, ...]] = {}

    def affine_jacobians(self, dt: float, m: int, nc: int) -> tuple[np.ndarray, ...]:
        """``A, B, V_s, V_u`` of :meth:`affine_terms` as read-only (m, nc, ...) views, cached."""
        key = (dt, m, nc)
        views = self._affine_views.get(key)
        if views is None:
            _, A, B, _, Vs, Vu = self.affine_terms(dt)
            views = tuple(np.broadcast_to(M, (m, nc, *M.shape)) for M in (A, B, Vs, Vu))
            if len(self._affine_views) >= 16:
                self._affine_views.pop(next(iter(self._affine_views)))
            self._affine_views[key] = views
        return views

    def affine_terms(self, dt: float) -> tuple[np.ndarray, ...]:
        """For affine dynamics: ``(c, A, B, v0, V_s, V_u)`` with ``s_next = A s + B u + c`` and
        ``v = V_s s + V_u u + v0`` at this ``dt`` (the linearisation at ``s = 0, u = 0``)."""
        terms = self._affine_terms.get(dt)
        if terms is None:
            outs = self.linearise(np.zeros(self.ns), np.zeros(self.nu), dt)
            terms = tuple(np.array(o, dtype=float) for o in outs)
            for t in terms:
                t.setflags(write=False)  # shared by every step (and by the row caches keyed on them)
            c, A, B, v0, Vs, Vu = terms
            terms = (c.reshape(-1), A, B, v0.reshape(-1), Vs.reshape(-1, self.ns), Vu.reshape(-1, self.nu))
            self._affine_terms[dt] = terms
        return terms

    def along(self, horizon: int, count: int) -> ca.Function:
        """(S (ns, nc+1), U (nu, nc), dt) -> per-step linearisation, mapped over ``count`` robots."""
        key = ("along", horizon, count)
        if key not in self._cache:
            S = ca.SX.sym("S", self.ns, horizon + 1)
            U = ca.SX.sym("U", self.nu, horizon)
            dt = ca.SX.sym("dt")
            outs = self.linearise.map(horizon)(S[:, :horizon], U, dt)
            fun = ca.Function("along", [S, U, dt], [S, *outs])
            self._cache[key] = fun.map(count) if count > 1 else fun
        return self._cache[key]

    def rollout_and_linearise(self, horizon: int, count: int) -> ca.Function:
        """(s0 (ns,), U (nu, nc), dt) -> rollout and its linearisation, mapped over ``count`` robots."""
        key = ("rollout", horizon, count)
        if key not in self._cache:
            s0 = ca.SX.sym("s0", self.ns)
            U = ca.SX.sym("U", self.nu, horizon)
            dt = ca.SX.sym("dt")
            rest = self.step.mapaccum(horizon)(s0, U, dt)
            S = ca.horzcat(s0, rest)
            outs = self.linearise.map(horizon)(S[:, :horizon], U, dt)
            fun = ca.Function("rollout", [s0, U, dt], [S, *outs])
            self._cache[key] = fun.map(count) if count > 1 else fun
        return self._cache[key]

    def plant(self, substeps: int, count: int) -> ca.Function:
        """(s (ns,), u (nu,), dt) -> state after ``substeps`` Euler steps of ``f``, mapped."""
        key = ("plant", substeps, count)
        if key not in self._cache:
            s = ca.SX.sym("s", self.ns)
            u = ca.SX.sym("u", self.nu)
            dt = ca.SX.sym("dt")
            h = dt / substeps
            x = s
            for _ in range(substeps):
                x = x + h * self.dynamics(x, u)
            fun = ca.Function("plant", [s, u, dt], [x])
            self._cache[key] = fun.map(count) if count > 1 else fun
        return self._cache[key]

    def plant_evaluator(self, substeps: int, count: int) -> DenseEvaluator:
        """:meth:`plant` with its output densified, as a :class:`DenseEvaluator` (cached)."""
        key = ("plant-evaluator", substeps, count)
        if key not in self._cache:
            fun = self.plant(substeps, count)
            symbols = [ca.MX.sym(f"in{k}", fun.sparsity_in(k)) for k in range(fun.n_in())]
            dense = ca.Function("plant_dense", symbols, [ca.densify(fun(*symbols))])
            self._cache[key] = DenseEvaluator(dense)
        return self._cache[key]


_FUNCTIONS: dict[tuple, _ModelFunctions] = {}


def _functions_for(dynamics: ca.Function, discretisation, position) -> _ModelFunctions:
    disc_key = id(discretisation) if isinstance(discretisation, ca.Function) else discretisation
    key = (id(dynamics), disc_key, tuple(position) if position is not None else None)
    entry = _FUNCTIONS.get(key)
    if entry is None:
        entry = _ModelFunctions(dynamics, discretisation, position)
        _FUNCTIONS[key] = entry
    return entry


def _bounds(value, default: float, size: int, what: str, name: str) -> np.ndarray:
    arr = np.full(size, default) if value is None else np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise TaskError(f"model {name!r}: {what} needs {size} entries (one per input), got shape {arr.shape}")
    if np.any(np.isnan(arr)):
        raise TaskError(f"model {name!r}: {what} has NaN entries")
    arr = arr.astype(float, copy=True)
    arr.setflags(write=False)
    return arr


def _batch(arr, shape: tuple[int, ...], what: str) -> np.ndarray:
    out = np.asarray(arr, dtype=float)
    if out.shape != shape:
        raise TaskError(f"{what} must have shape {shape}, got {out.shape}")
    return out


class RobotModel:
    """A robot type: continuous dynamics (eq. 1), discretisation, limits.

    Args:
        dynamics: ``casadi.Function`` ``(s (ns,), u (nu,)) -> s_dot (ns,)``; SX
            or MX, any expression CasADi can differentiate.
        name: the type's name, used in messages and for selecting robots by type.
        state_names: ``ns`` labels (default ``s0, s1, ...``); partial-state goals
            refer to them.
        input_names: ``nu`` labels (default ``u0, u1, ...``).
        input_min, input_max: limits of eq. (17), scalars or (nu,); infinite
            entries are unconstrained.
        rate_min, rate_max: limits of eq. (18) on ``u_k - u_{k-1}`` **per control
            step** (not per second), scalars or (nu,).
        position: indices of the planar position ``r = (x, y)`` in the state, or
            ``None`` for a robot without one (tasks on positions then refuse it).
        discretisation: ``"euler"`` (eq. 16), ``"midpoint"`` (explicit mid-point
            rule) or a ``casadi.Function`` ``(s, u, dt) -> s_next``.
    """

    def __init__(
        self,
        dynamics: ca.Function,
        *,
        name: str = "robot",
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        input_min=None,
        input_max=None,
        rate_min=None,
        rate_max=None,
        position: Sequence[int] | None = (0, 1),
        discretisation: str | ca.Function = "euler",
    ) -> None:
        if not isinstance(dynamics, ca.Function):
            raise TaskError(f"model {name!r}: dynamics must be a casadi.Function, got {type(dynamics).__name__}")
        if dynamics.n_in() != 2 or dynamics.n_out() < 1:
            raise TaskError(
                f"model {name!r}: dynamics must map (s, u) to s_dot; got {dynamics.n_in()} inputs, "
                f"{dynamics.n_out()} outputs"
            )
        ns, nu = dynamics.size1_in(0), dynamics.size1_in(1)
        if dynamics.size2_in(0) != 1 or dynamics.size2_in(1) != 1 or dynamics.size_out(0) != (ns, 1):
            raise TaskError(
                f"model {name!r}: dynamics must take column vectors s ({ns},) and u ({nu},) and return "
                f"s_dot ({ns},); got inputs {dynamics.size_in(0)}, {dynamics.size_in(1)} and output "
                f"{dynamics.size_out(0)}"
            )
        if isinstance(discretisation, str) and discretisation not in DISCRETISATIONS:
            raise TaskError(
                f"model {name!r}: unknown discretisation {discretisation!r}; use one of {DISCRETISATIONS} "
                "or a casadi.Function (s, u, dt) -> s_next"
            )
        self.name = name
        self.n_states = ns
        self.n_inputs = nu
        self.state_names = tuple(state_names) if state_names is not None else tuple(f"s{i}" for i in range(ns))
        self.input_names = tuple(input_names) if input_names is not None else tuple(f"u{i}" for i in range(nu))
        if len(self.state_names) != ns or len(self.input_names) != nu:
            raise TaskError(
                f"model {name!r}: {len(self.state_names)} state names for {ns} states and "
                f"{len(self.input_names)} input names for {nu} inputs"
            )
        if position is not None:
            position = tuple(int(i) for i in position)
            if len(position) != 2 or not all(0 <= i < ns for i in position):
                raise TaskError(f"model {name!r}: position must be two state indices in [0, {ns}), got {position}")
        self.position = position
        self.input_min = _bounds(input_min, -np.inf, nu, "input_min", name)
        self.input_max = _bounds(input_max, np.inf, nu, "input_max", name)
        self.rate_min = _bounds(rate_min, -np.inf, nu, "rate_min", name)
        self.rate_max = _bounds(rate_max, np.inf, nu, "rate_max", name)
        for lo, hi, what in ((self.input_min, self.input_max, "input"), (self.rate_min, self.rate_max, "rate")):
            if np.any(lo > hi):
                raise TaskError(f"model {name!r}: {what} limits have min > max ({lo} > {hi})")
        self.discretisation = discretisation
        self._fun = _functions_for(dynamics, discretisation, position)

    # -- identity ---------------------------------------------------------------
    @property
    def group_key(self) -> int:
        """Robots whose models share this key are linearised in one mapped call."""
        return id(self._fun)

    @property
    def functions(self) -> _ModelFunctions:
        """The cached CasADi functions (``continuous``, ``step``, ``linearise``, ...)."""
        return self._fun

    def state_index(self, component: str | int) -> int:
        """Index of a state component given by name or index."""
        if isinstance(component, str):
            if component not in self.state_names:
                raise KeyError(component)
            return self.state_names.index(component)
        idx = int(component)
        if not 0 <= idx < self.n_states:
            raise KeyError(component)
        return idx

    def __repr__(self) -> str:
        disc = self.discretisation if isinstance(self.discretisation, str) else "custom"
        return (
            f"{type(self).__name__}(name={self.name!r}, states={self.state_names}, "
            f"inputs={self.input_names}, discretisation={disc!r})"
        )

    # -- single evaluations (readable; for tests and notebooks) -------------------
    def continuous(self, s, u) -> np.ndarray:
        """``f(s, u)``, shape (ns,)."""
        return np.asarray(self._fun.continuous(s, u)).reshape(-1)

    def discrete(self, s, u, dt: float) -> np.ndarray:
        """One step of the discrete model ``F(s, u, dt)``, shape (ns,)."""
        return np.asarray(self._fun.step(s, u, dt)).reshape(-1)

    def jacobians(self, s, u, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` of eq. (2) at ``(s, u)``: shapes (ns, ns) and (ns, nu)."""
        out = self._fun.linearise(s, u, dt)
        return np.asarray(out[1]), np.asarray(out[2])

    def velocity(self, s, u) -> np.ndarray:
        """Planar velocity ``f(s, u)[position]``, shape (2,)."""
        return np.asarray(self._fun.linearise(s, u, 0.0)[3]).reshape(-1)

    def rollout(self, s0, inputs, dt: float) -> np.ndarray:
        """States ``s_0..s_nc`` of the discrete model under ``inputs`` (nc, nu): (nc+1, ns)."""
        inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
        out = self.linearise_rollout(np.asarray(s0, dtype=float)[None], inputs[None], dt)
        return out["states"][0]

    # -- batch evaluations (one mapped call for m robots over the horizon) --------
    def linearise_rollout(self, s0: np.ndarray, inputs: np.ndarray, dt: float) -> dict[str, np.ndarray]:
        """Roll the discrete model out from ``s0`` and linearise along the result.

        Args:
            s0: (m, ns) initial states of ``m`` robots of this type.
            inputs: (m, nc, nu) nominal inputs ``u_bar_0..u_bar_{nc-1}``.
            dt: control period in seconds.

        Returns:
            Arrays ``states`` (m, nc+1, ns), ``next_states`` (m, nc, ns) =
            ``F(s_k, u_k)``, ``A`` (m, nc, ns, ns), ``B`` (m, nc, ns, nu),
            ``velocity`` (m, nc, 2), ``velocity_ds`` (m, nc, 2, ns),
            ``velocity_du`` (m, nc, 2, nu).
        """
        m, nc = inputs.shape[0], inputs.shape[1]
        s0 = _batch(s0, (m, self.n_states), f"{self.name}: initial states")
        inputs = _batch(inputs, (m, nc, self.n_inputs), f"{self.name}: inputs")
        fun = self._fun.rollout_and_linearise(nc, m)
        outs = fun(s0.T, inputs.reshape(m * nc, self.n_inputs).T, dt)
        return self._unpack(outs, m, nc)

    def linearise_along(self, states: np.ndarray, inputs: np.ndarray, dt: float) -> dict[str, np.ndarray]:
        """Linearise along a given nominal trajectory (states need not be a rollout).

        Args:
            states: (m, nc+1, ns) nominal states ``s_bar_0..s_bar_nc``.
            inputs: (m, nc, nu) nominal inputs.
            dt: control period in seconds.

        Returns:
            The same arrays as :meth:`linearise_rollout`; ``next_states`` then
            differs from ``states[:, 1:]`` by the shooting defects.
        """
        m, nc = inputs.shape[0], inputs.shape[1]
        states = _batch(states, (m, nc + 1, self.n_states), f"{self.name}: nominal states")
        inputs = _batch(inputs, (m, nc, self.n_inputs), f"{self.name}: inputs")
        fun = self._fun.along(nc, m)
        outs = fun(states.reshape(m * (nc + 1), self.n_states).T, inputs.reshape(m * nc, self.n_inputs).T, dt)
        return self._unpack(outs, m, nc)

    def _unpack(self, outs, m: int, nc: int) -> dict[str, np.ndarray]:
        ns, nu = self.n_states, self.n_inputs
        nv = 2 if self.position is not None else 0

        def blocks(dm, rows: int, cols: int) -> np.ndarray:
            # mapped output: rows x (m * nc * cols), block (a, k) at columns (a*nc + k)*cols
            arr = np.asarray(dm).reshape(rows, m, nc, cols)
            return arr.transpose(1, 2, 0, 3)

        S, S_next, A, B, V, Vs, Vu = outs
        return {
            "states": np.asarray(S).reshape(ns, m, nc + 1).transpose(1, 2, 0),
            "next_states": np.asarray(S_next).reshape(ns, m, nc).transpose(1, 2, 0),
            "A": blocks(A, ns, ns),
            "B": blocks(B, ns, nu),
            "velocity": np.asarray(V).reshape(nv, m, nc).transpose(1, 2, 0),
            "velocity_ds": blocks(Vs, nv, ns),
            "velocity_du": blocks(Vu, nv, nu),
        }

    def plant_step(self, states: np.ndarray, inputs: np.ndarray, dt: float, substeps: int = 10) -> np.ndarray:
        """Integrate the continuous model over ``dt`` with ``substeps`` Euler steps.

        Args:
            states: (m, ns) current states; inputs: (m, nu), held constant.

        Returns:
            (m, ns) states after ``dt`` seconds.
        """
        states = np.atleast_2d(np.asarray(states, dtype=float))
        inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
        m = states.shape[0]
        states = _batch(states, (m, self.n_states), f"{self.name}: plant states")
        inputs = _batch(inputs, (m, self.n_inputs), f"{self.name}: plant inputs")
        # (ns, m) and (nu, m) in column-major order are the C-order ravels of (m, ns) and (m, nu)
        out = self._fun.plant_evaluator(int(substeps), m)(states.reshape(-1), inputs.reshape(-1), dt)
        return out.reshape(m, self.n_states)


@cache
def _unicycle_dynamics() -> ca.Function:
    s, u = ca.SX.sym("s", 3), ca.SX.sym("u", 2)
    f = ca.vertcat(u[0] * ca.cos(s[2]), u[0] * ca.sin(s[2]), u[1])
    return ca.Function("unicycle", [s, u], [f], ["s", "u"], ["s_dot"])


@cache
def _omnidirectional_dynamics() -> ca.Function:
    s, u = ca.SX.sym("s", 2), ca.SX.sym("u", 2)
    return ca.Function("omnidirectional", [s, u], [u], ["s", "u"], ["s_dot"])


class Unicycle(RobotModel):
    """Unicycle: state ``(x, y, theta)`` [m, m, rad], input ``(v, omega)`` [m/s, rad/s].

    ``f(s, u) = (v cos theta, v sin theta, omega)``; Euler gives eq. (16). The
    default limits are those of the authors' code: ``|v| <= 5``,
    ``|omega| <= 1``, ``|dv| <= 0.95`` and ``|domega| <= 0.9`` per step.
    ``discretisation="midpoint"`` gives ``x+ = x + dt v cos(theta + dt omega / 2)``.
    """

    def __init__(
        self,
        *,
        discretisation: str | ca.Function = "euler",
        input_min=(-5.0, -1.0),
        input_max=(5.0, 1.0),
        rate_min=(-0.95, -0.9),
        rate_max=(0.95, 0.9),
        name: str = "unicycle",
    ) -> None:
        super().__init__(
            _unicycle_dynamics(),
            name=name,
            state_names=("x", "y", "theta"),
            input_names=("v", "omega"),
            input_min=input_min,
            input_max=input_max,
            rate_min=rate_min,
            rate_max=rate_max,
            position=(0, 1),
            discretisation=discretisation,
        )


class Omnidirectional(RobotModel):
    """Omnidirectional robot: state ``(x, y)`` [m], input ``(vx, vy)`` [m/s], ``f = u``.

    Default limits: ``|vx|, |vy| <= 5``; per step ``|dvx| <= 0.95``, ``|dvy| <= 0.9``.
    Both discretisations coincide for this linear model.
    """

    def __init__(
        self,
        *,
        discretisation: str | ca.Function = "euler",
        input_min=(-5.0, -5.0),
        input_max=(5.0, 5.0),
        rate_min=(-0.95, -0.9),
        rate_max=(0.95, 0.9),
        name: str = "omnidirectional",
    ) -> None:
        super().__init__(
            _omnidirectional_dynamics(),
            name=name,
            state_names=("x", "y"),
            input_names=("vx", "vy"),
            input_min=input_min,
            input_max=input_max,
            rate_min=rate_min,
            rate_max=rate_max,
            position=(0, 1),
            discretisation=discretisation,
        )
