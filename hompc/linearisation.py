"""The linearisation point of one MPC step: nominal trajectory and Jacobians.

The HO-MPC of Section III-B linearises every task around a *nominal
trajectory* ``(s_bar_{i,0..nc}, u_bar_{i,0..nc-1})`` of every robot: by
default the previous plan's inputs shifted by one step and rolled out through
the discrete model from the measured state ``s_bar_{i,0}``. A
:class:`LinearisationPoint` holds that trajectory together with everything the
tasks need to write their rows: the dynamics Jacobians ``A_{i,k}, B_{i,k}``
(eq. 2), the shooting defects, the planar positions and velocities with their
Jacobians, the last applied inputs (for the first rate-limit step) and the
optimisation-vector :class:`~hompc.layout.Layout`.

Everything is computed per robot type with one mapped CasADi call
(:meth:`~hompc.RobotModel.linearise_rollout`). For the built-in
:class:`~hompc.models.RobotModel` the call's seven outputs are packed into one
vector by a cached wrapper function, so that only one CasADi matrix is
converted to numpy per type and step (the values are the same).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from weakref import WeakKeyDictionary

import casadi as ca
import numpy as np

from hompc.errors import TaskError
from hompc.layout import Layout
from hompc.models import DenseEvaluator, RobotModel

__all__ = ["GroupPoint", "Lookahead", "LinearisationPoint", "Plan", "gather_indices", "position_reach"]


@dataclass
class GroupPoint:
    """Nominal trajectory and Jacobians of the ``m`` robots of one type.

    Shapes (``nc`` steps, ``ns`` states, ``nu`` inputs): ``states`` (m, nc+1, ns),
    ``inputs`` (m, nc, nu), ``next_states`` (m, nc, ns) ``= F(s_bar_k, u_bar_k)``,
    ``A`` (m, nc, ns, ns), ``B`` (m, nc, ns, nu), ``velocity`` (m, nc, 2) and its
    Jacobians ``velocity_ds`` (m, nc, 2, ns), ``velocity_du`` (m, nc, 2, nu).
    """

    robots: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    next_states: np.ndarray
    A: np.ndarray
    B: np.ndarray
    velocity: np.ndarray
    velocity_ds: np.ndarray
    velocity_du: np.ndarray

    @property
    def defects(self) -> np.ndarray:
        """Shooting gaps ``F(s_bar_k, u_bar_k) - s_bar_{k+1}``, (m, nc, ns); zero for a rollout."""
        return self.next_states - self.states[:, 1:]


@dataclass(frozen=True)
class Lookahead:
    """The one-step prediction from each horizon state, for the ``m`` robots of one type.

    For state step ``j = 1..nc`` (array index ``j - 1``), with ``F`` the discrete
    model (eq. 16 or the mid-point rule)::

        next_states[:, j-1] = F(s_bar_j, u_bar_{j-1})
        A[:, j-1] = dF/ds (s_bar_j, u_bar_{j-1})      B[:, j-1] = dF/du (s_bar_j, u_bar_{j-1})

    Shapes: ``next_states`` (m, nc, ns), ``A`` (m, nc, ns, ns), ``B`` (m, nc, ns, nu).
    A task row on ``F_c(s_j, u_{j-1}) = value`` is then, to first order,
    ``A[c] s~_j + B[c] u~_{j-1} = value - next_states[c]``: the nominal state ``s_bar_j``
    moved one more step with the input that led to it.
    """

    next_states: np.ndarray
    A: np.ndarray
    B: np.ndarray
    #: when the three arrays are views of one packed vector: that vector and the views' layout
    #: (see :func:`gather_indices`), else ``None``
    packed: tuple[np.ndarray, tuple] | None = field(default=None, repr=False, compare=False)


def gather_indices(views: tuple) -> dict[str, np.ndarray]:
    """For a packed layout (``Lookahead.packed[1]``): per array name, the index of each entry in the packed vector.

    ``packed_vector.take(gather_indices(views)["A"][index])`` is ``A[index]`` (a gather, the same values).
    """
    size = max(hi for _, _, hi, _, _ in views)
    where = np.arange(size)
    return {name: where[lo:hi].reshape(shape).transpose(axes) for name, lo, hi, shape, axes in views}


@dataclass
class Plan:
    """States and inputs of every robot over the horizon.

    Attributes:
        states: per robot, (nc+1, ns_i) states ``s_0..s_nc``.
        inputs: per robot, (nc, nu_i) inputs ``u_0..u_{nc-1}``.
    """

    states: list[np.ndarray]
    inputs: list[np.ndarray]


@dataclass
class LinearisationPoint:
    """Everything a task needs to write its rows at one control step.

    Attributes:
        layout: the optimisation-vector layout.
        dt: control period in seconds.
        time: time of the measured state in seconds.
        groups: one :class:`GroupPoint` per robot type, in ``layout.groups`` order.
        positions: (n_r, nc+1, 2) nominal positions ``r_bar_{i,k}`` (NaN for
            robots without a position); ``positions[:, 0]`` are the measured ones.
        velocities: (n_r, nc, 2) nominal planar velocities.
        last_inputs: per robot, the input applied at the previous step (nu_i,),
            or ``None`` before the first step.
        reach_tie_first: see :meth:`reach`.
    """

    layout: Layout
    dt: float
    time: float
    groups: list[GroupPoint]
    positions: np.ndarray = field(repr=False)
    velocities: np.ndarray = field(repr=False)
    last_inputs: list[np.ndarray | None] = field(repr=False)
    _lookahead: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    reach_tie_first: bool | None = field(default=None, repr=False)
    _reach: np.ndarray | None = field(default=None, repr=False)

    def reach(self) -> np.ndarray | None:
        """:func:`hompc.linearisation.position_reach` of this point (once), or ``None`` if it may not hold.

        :class:`hompc.HOMPC` sets ``reach_tie_first`` (its rate limits' ``tie_first``) when its
        model levels sit above every task; a point built otherwise has no reach bound.
        """
        if self.reach_tie_first is None:
            return None
        if self._reach is None:
            self._reach = position_reach(self, tie_first=self.reach_tie_first)
        return self._reach

    @classmethod
    def rollout(
        cls,
        layout: Layout,
        measured_states: Sequence,
        nominal_inputs: Sequence,
        dt: float,
        *,
        time: float = 0.0,
        last_inputs: Sequence | None = None,
    ) -> LinearisationPoint:
        """Roll ``nominal_inputs`` out from ``measured_states`` and linearise along it.

        Args:
            layout: the fleet and horizon.
            measured_states: per robot, the state (ns_i,).
            nominal_inputs: per robot, (nc, nu_i) inputs ``u_bar_0..u_bar_{nc-1}``.
            dt: control period in seconds.
            time: time stamp of the measurement.
            last_inputs: per robot, the last applied input (or ``None``).
        """
        states = check_states(layout, measured_states)
        inputs = _check_inputs(layout, nominal_inputs)
        groups = []
        for group in layout.groups:
            idx = group.robots
            S0 = np.array([states[i] for i in idx])
            U = np.array([inputs[i] for i in idx])
            groups.append(GroupPoint(robots=idx, inputs=U, **_linearise(group.model, "rollout", S0, U, dt)))
        return cls._assemble(layout, groups, dt, time, last_inputs)

    @classmethod
    def along(
        cls,
        layout: Layout,
        nominal_states: Sequence,
        nominal_inputs: Sequence,
        dt: float,
        *,
        time: float = 0.0,
        last_inputs: Sequence | None = None,
    ) -> LinearisationPoint:
        """Linearise along a given nominal trajectory (multiple shooting allows gaps).

        Args:
            nominal_states: per robot, (nc+1, ns_i); row 0 is the measured state.
            nominal_inputs: per robot, (nc, nu_i).
        """
        nc = layout.horizon
        if len(nominal_states) != layout.n_robots:
            raise TaskError(f"{len(nominal_states)} nominal state trajectories for {layout.n_robots} robots")
        S = []
        for i, (model, traj) in enumerate(zip(layout.fleet, nominal_states)):
            arr = np.asarray(traj, dtype=float)
            if arr.shape != (nc + 1, model.n_states):
                raise TaskError(
                    f"robot {i} ({model.name}): nominal states need shape ({nc + 1}, {model.n_states}), got {arr.shape}"
                )
            S.append(arr)
        inputs = _check_inputs(layout, nominal_inputs)
        check_states(layout, [s[0] for s in S])
        groups = []
        for group in layout.groups:
            idx = group.robots
            U = np.array([inputs[i] for i in idx])
            out = _linearise(group.model, "along", np.array([S[i] for i in idx]), U, dt)
            groups.append(GroupPoint(robots=idx, inputs=U, **out))
        return cls._assemble(layout, groups, dt, time, last_inputs)

    @classmethod
    def _assemble(cls, layout, groups, dt, time, last_inputs) -> LinearisationPoint:
        nr, nc = layout.n_robots, layout.horizon
        pos = layout.groups[0].model.position if len(groups) == 1 else None
        if pos is not None and pos[1] == pos[0] + 1:  # one type (robots 0..n_r-1 in order), adjacent position entries
            positions = groups[0].states[:, :, pos[0] : pos[0] + 2].copy()
            velocities = groups[0].velocity.copy()
        else:
            positions = np.full((nr, nc + 1, 2), np.nan)
            velocities = np.full((nr, nc, 2), np.nan)
            for group, gp in zip(layout.groups, groups):
                if group.model.position is not None:
                    positions[gp.robots] = gp.states[:, :, list(group.model.position)]
                    velocities[gp.robots] = gp.velocity
        last = _check_last_inputs(layout, last_inputs)
        return cls(
            layout=layout,
            dt=float(dt),
            time=float(time),
            groups=groups,
            positions=positions,
            velocities=velocities,
            last_inputs=last,
        )

    def lookahead(self, group: int) -> Lookahead:
        """``F(s_bar_j, u_bar_{j-1})`` and its Jacobians, ``j = 1..nc``, for robot type ``group``.

        Computed on the first call (one mapped CasADi call for the group, or
        numpy for affine models) and kept with this point; tasks with
        ``rows="state"`` never call it.

        Args:
            group: index into :attr:`groups` (``layout.group_of[robot]``).
        """
        hit = self._lookahead.get(group)
        if hit is None:
            gp = self.groups[group]
            hit = self._lookahead[group] = _lookahead(self.layout.groups[group].model, gp.states, gp.inputs, self.dt)
        return hit

    # -- per-robot views -----------------------------------------------------------
    def group_point(self, robot: int) -> tuple[GroupPoint, int]:
        """The group of ``robot`` and its slot in the group's arrays."""
        return self.groups[self.layout.group_of[robot]], int(self.layout.slot_of[robot])

    def states(self, robot: int) -> np.ndarray:
        """Nominal states of one robot, (nc+1, ns)."""
        gp, a = self.group_point(robot)
        return gp.states[a]

    def inputs(self, robot: int) -> np.ndarray:
        """Nominal inputs of one robot, (nc, nu)."""
        gp, a = self.group_point(robot)
        return gp.inputs[a]

    @property
    def measured_states(self) -> list[np.ndarray]:
        """The fixed states ``s_{i,0}``."""
        return [self.states(i) for i in range(self.layout.n_robots)]

    @property
    def nominal(self) -> Plan:
        """The nominal trajectory as a :class:`Plan`."""
        nr = self.layout.n_robots
        return Plan([self.states(i).copy() for i in range(nr)], [self.inputs(i).copy() for i in range(nr)])

    def plan(self, x: np.ndarray) -> Plan:
        """States and inputs ``s_bar + s~``, ``u_bar + u~`` for a solution ``x`` (n,)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        lay = self.layout
        if x.shape != (lay.n,):
            raise TaskError(f"solution has shape {x.shape}, the layout needs ({lay.n},)")
        states: list = [None] * lay.n_robots
        inputs: list = [None] * lay.n_robots
        for g, (group, gp) in enumerate(zip(lay.groups, self.groups)):
            s_cols, u_cols = lay.group_columns(g)
            S = gp.states.copy()
            S[:, 1:] += x[s_cols]
            U = gp.inputs + x[u_cols]
            for a, i in enumerate(group.robots.tolist()):
                states[i], inputs[i] = S[a], U[a]
        return Plan(states, inputs)


def _check_last_inputs(layout: Layout, last_inputs) -> list[np.ndarray | None]:
    """Validate the last applied inputs: per robot a (nu_i,) vector or ``None``."""
    nr = layout.n_robots
    if last_inputs is None:
        return [None] * nr
    if len(last_inputs) != nr:
        raise TaskError(f"{len(last_inputs)} last inputs for {nr} robots")
    if all(
        type(u) is np.ndarray and u.dtype == np.float64 and u.shape == (m.n_inputs,)
        for m, u in zip(layout.fleet, last_inputs)
    ):
        return list(last_inputs)  # already what the loop below makes of them (the same values)
    last = []
    for i, (model, u) in enumerate(zip(layout.fleet, last_inputs)):
        if u is None:
            last.append(None)
            continue
        arr = np.asarray(u, dtype=float).reshape(-1)
        if arr.shape != (model.n_inputs,):
            raise TaskError(f"robot {i} ({model.name}): last input has shape {arr.shape}, expected ({model.n_inputs},)")
        last.append(arr)
    return last


#: Per model-functions object: ``{(kind, horizon, count): packed casadi.Function}``.
_PACKED: WeakKeyDictionary = WeakKeyDictionary()


def _linearise(
    model: RobotModel, kind: str, states: np.ndarray, inputs: np.ndarray, dt: float, keep_packed: list | None = None
) -> dict:
    """``model.linearise_rollout`` (kind ``"rollout"``) or ``model.linearise_along`` (``"along"``).

    For a model that does not override those methods (or ``_unpack``), the mapped
    CasADi function is wrapped once in a function returning all seven outputs
    stacked in one dense column, evaluated through its buffer (:class:`~hompc.models.DenseEvaluator`).
    Same function, same numbers; the arrays are views of that column with the layout of
    ``RobotModel._unpack`` (:func:`_views`). ``keep_packed``: a list that receives
    ``(column, layout)`` (only on this path).
    """
    method = "linearise_rollout" if kind == "rollout" else "linearise_along"
    cls = type(model)
    if getattr(cls, method) is not getattr(RobotModel, method) or cls._unpack is not RobotModel._unpack:
        return getattr(model, method)(states, inputs, dt)
    m, nc, _ = inputs.shape
    fns = model.functions
    if fns.affine:
        return _affine(fns, kind, states, inputs, float(dt))
    per_model = _PACKED.get(fns)
    if per_model is None:
        per_model = _PACKED[fns] = {}
    key = (kind, nc, m)
    entry = per_model.get(key)
    if entry is None:
        fun = fns.rollout_and_linearise(nc, m) if kind == "rollout" else fns.along(nc, m)
        symbols = [ca.MX.sym(f"in{k}", fun.sparsity_in(k)) for k in range(fun.n_in())]
        outs = fun(*symbols)
        packed = ca.Function(f"packed_{kind}", symbols, [ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])])
        entry = per_model[key] = (DenseEvaluator(packed), tuple(_views(fun, m, nc, model.n_states, fns.nu)))
    evaluate, views = entry
    # the inputs are (ns, m) or (ns, m (nc+1)) and (nu, m nc), column-major: the C-order ravel
    # of states (m, ns) or (m, nc+1, ns) and of inputs (m, nc, nu)
    flat = evaluate(states.reshape(-1), inputs.reshape(-1), dt)
    if keep_packed is not None:  # the caller wants the vector and the layout too
        keep_packed.append((flat, views))
    # views of disjoint parts of the fresh vector (writeable, as copies would be: the Jacobians
    # of this step, never taken for constant ones by hompc.tasks.base.constant_matrix)
    return {name: flat[lo:hi].reshape(shape).transpose(axes) for name, lo, hi, shape, axes in views}


#: The arrays of :meth:`RobotModel._unpack` and the piece of the packed output each is: (name, piece layout).
_PIECES = (
    ("states", "states"),
    ("next_states", "steps"),
    ("A", "blocks_s"),
    ("B", "blocks_u"),
    ("velocity", "steps"),
    ("velocity_ds", "blocks_s"),
    ("velocity_du", "blocks_u"),
)


def _views(fun, m: int, nc: int, ns: int, nu: int) -> list[tuple]:
    """How :meth:`RobotModel._unpack`'s arrays lie in the packed output of the mapped ``fun``: views, no copies.

    Output ``k`` of ``fun`` is a (rows, m * steps * cols) matrix whose block ``(a, j)`` (robot
    ``a``, step ``j``) holds columns ``(a steps + j) cols ..``; packed column-major (``ca.vec``),
    its entry ``(r, (a steps + j) cols + c)`` is at ``((a steps + j) cols + c) rows + r``: the
    C-order array (m, steps, cols, rows), axes swapped to (m, steps, rows, cols) (the same
    values as ``_unpack``'s reshapes of each piece).
    """
    out, start = [], 0
    for k, (name, layout) in enumerate(_PIECES):
        rows, total = fun.size_out(k)
        size = rows * total
        if layout == "states":  # (ns, m (nc+1)) -> (m, nc+1, ns)
            shape, axes = (m, nc + 1, rows), (0, 1, 2)
        elif layout == "steps":  # (r, m nc) -> (m, nc, r)
            shape, axes = (m, nc, rows), (0, 1, 2)
        else:  # (r, m nc cols) -> (m, nc, r, cols)
            cols = ns if layout == "blocks_s" else nu
            shape, axes = (m, nc, cols, rows), (0, 1, 3, 2)
        out.append((name, start, start + size, shape, axes))
        start += size
    return out


def _lookahead(model: RobotModel, states: np.ndarray, inputs: np.ndarray, dt: float) -> Lookahead:
    """:class:`Lookahead` of one type from its nominal ``states`` (m, nc+1, ns) and ``inputs`` (m, nc, nu).

    The linearisation "along" a trajectory evaluates ``F`` and its Jacobians at
    ``(S[:, k], U[:, k])``, ``k = 0..nc-1``; given the states shifted by one step
    (``S[:, k] = s_bar_{k+1}``; the last column is padding, never read) it is
    exactly the lookahead. Same path (packed or affine) as the nominal linearisation.
    """
    shifted = np.concatenate([states[:, 1:], states[:, -1:]], axis=1)
    packed: list = []
    out = _linearise(model, "along", shifted, inputs, dt, packed)
    return Lookahead(next_states=out["next_states"], A=out["A"], B=out["B"], packed=packed[0] if packed else None)


def _affine(fns, kind: str, states: np.ndarray, inputs: np.ndarray, dt: float) -> dict:
    """The arrays of ``model._unpack`` for affine dynamics, from its constant Jacobians (numpy).

    ``s_next = A s + B u + c`` and ``v = V_s s + V_u u + v0`` hold exactly for every ``(s, u)``
    (the Jacobians do not depend on them), so this is the CasADi evaluation in other words.
    """
    c, A, B, v0, Vs, Vu = fns.affine_terms(dt)
    m, nc, _ = inputs.shape
    if kind == "rollout":
        S = np.empty((m, nc + 1, fns.ns))
        S[:, 0] = states
        for k in range(nc):
            S[:, k + 1] = S[:, k] @ A.T + inputs[:, k] @ B.T + c
        nxt = S[:, 1:].copy()
    else:
        S = states.copy()
        nxt = S[:, :nc] @ A.T + inputs @ B.T + c
    cur = S[:, :nc]
    nv = v0.size
    # the constant Jacobians as read-only broadcast views (no copy per robot and step)
    A_b, B_b, Vs_b, Vu_b = fns.affine_jacobians(dt, m, nc)
    return {
        "states": S,
        "next_states": nxt,
        "A": A_b,
        "B": B_b,
        "velocity": cur @ Vs.T + inputs @ Vu.T + v0 if nv else np.zeros((m, nc, 0)),
        "velocity_ds": Vs_b,
        "velocity_du": Vu_b,
    }


def check_states(layout: Layout, states) -> list[np.ndarray]:
    """Validate measured states: one finite (ns_i,) vector per robot."""
    if isinstance(states, np.ndarray) and states.ndim == 2 and len(set(layout.n_states.tolist())) == 1:
        states = list(states)
    if isinstance(states, np.ndarray) and states.ndim != 2:
        raise TaskError(f"states must be one vector per robot; got an array of shape {states.shape}")
    states = list(states)
    if len(states) != layout.n_robots:
        raise TaskError(f"got {len(states)} states for a fleet of {layout.n_robots} robots")
    # Fast path: shapes robot by robot, finiteness in one reduction; any problem -> the loop below,
    # which raises for the first bad robot.
    try:
        out = [np.asarray(s, dtype=float).reshape(-1) for s in states]
    except (TypeError, ValueError):
        out = None
    if out is not None and all(a.shape == (m.n_states,) for m, a in zip(layout.fleet, out)) and _all_finite(out):
        return out
    out = []
    for i, (model, s) in enumerate(zip(layout.fleet, states)):
        arr = np.asarray(s, dtype=float).reshape(-1)
        if arr.shape != (model.n_states,):
            raise TaskError(
                f"robot {i} ({model.name}): state has {arr.size} entries, expected {model.n_states} "
                f"({', '.join(model.state_names)})"
            )
        if not np.all(np.isfinite(arr)):
            raise TaskError(f"robot {i} ({model.name}): state {arr} has NaN or infinite entries")
        out.append(arr)
    return out


def _check_inputs(layout: Layout, inputs) -> list[np.ndarray]:
    inputs = list(inputs)
    nc = layout.horizon
    if len(inputs) != layout.n_robots:
        raise TaskError(f"got {len(inputs)} nominal input sequences for {layout.n_robots} robots")
    try:  # fast path as in check_states
        out = [np.asarray(u, dtype=float) for u in inputs]
    except (TypeError, ValueError):
        out = None
    if out is not None and all(a.shape == (nc, m.n_inputs) for m, a in zip(layout.fleet, out)) and _all_finite(out):
        return out
    out = []
    for i, (model, u) in enumerate(zip(layout.fleet, inputs)):
        arr = np.asarray(u, dtype=float)
        if arr.shape != (nc, model.n_inputs):
            raise TaskError(
                f"robot {i} ({model.name}): nominal inputs need shape ({nc}, {model.n_inputs}), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise TaskError(f"robot {i} ({model.name}): nominal inputs have NaN or infinite entries")
        out.append(arr)
    return out


def _all_finite(arrays: list[np.ndarray]) -> bool:
    """True if every entry of every array is finite (a sum that overflows gives a false ``False``)."""
    if len(arrays) == 1:
        return bool(np.isfinite(np.add.reduce(arrays[0], axis=None)))
    return bool(np.isfinite(np.add.reduce(np.concatenate([a.reshape(-1) for a in arrays]))))


#: Relative widening of the input intervals in :func:`position_reach`: the held limit rows let an
#: input exceed its bound by the solver's hold margin (about 1e-7 relative), never by this much.
REACH_MARGIN = 1e-6


def position_reach(point: LinearisationPoint, *, tie_first: bool) -> np.ndarray:
    """Upper bounds ``rho_{i,k}`` on ``||r~_{i,k}||`` for every plan the model levels allow, (n_r, nc+1).

    ``r~_{i,k} = r_{i,k} - r_bar_{i,k}`` is how far robot ``i``'s planned position at step ``k``
    may lie from the nominal one, for any ``x`` that satisfies the dynamics (2) (exactly: they
    are the first level) and the input limits (17) and input-rate limits (18) (to the solver's
    hold margin; these levels are always feasible, so their optimal slack is zero). From the
    limits, ``u_{i,l}`` lies in an interval per component: the box, intersected, when the first
    rate is tied to the last applied input ``u_{i,-1}``, with ``u_{i,-1} + (l + 1) [rate_min,
    rate_max]``; so ``|u~_{i,l}| <= w_{i,l} = max(hi - u_bar, u_bar - lo)``, widened by
    ``REACH_MARGIN``. The linearised dynamics give ``s~_{k+1} = A_k s~_k + B_k u~_k`` with
    ``s~_0 = 0`` (the measured state), so componentwise ``|s~_{k+1}| <= |A_k| |s~_k| + |B_k| w_k``,
    and ``rho_k`` is the norm of the position entries of that bound. Robots without a position,
    or with an infinite limit, get ``inf``.

    Used by :class:`hompc.tasks.CollisionAvoidance` to leave out rows that no allowed plan can
    make active. Valid only while the model levels sit above the task that uses it (as
    :class:`hompc.HOMPC` places them).
    """
    lay = point.layout
    nc = lay.horizon
    out = np.full((lay.n_robots, nc + 1), np.inf)
    out[:, 0] = 0.0
    for gp, group in zip(point.groups, lay.groups):
        model = group.model
        if model.position is None:
            continue
        models = [lay.fleet[i] for i in gp.robots]
        lo = np.stack([m.input_min for m in models])[:, None, :]  # (m, 1, nu): limits may differ per robot
        hi = np.stack([m.input_max for m in models])[:, None, :]
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            continue
        u_bar = gp.inputs  # (m, nc, nu)
        lo_k = np.broadcast_to(lo, u_bar.shape)
        hi_k = np.broadcast_to(hi, u_bar.shape)
        last = [point.last_inputs[i] for i in gp.robots]
        r_min = np.stack([m.rate_min for m in models])[:, None, :]
        r_max = np.stack([m.rate_max for m in models])[:, None, :]
        if tie_first and all(u is not None for u in last) and np.all(np.isfinite(r_min) & np.isfinite(r_max)):
            u_prev = np.stack(last)[:, None, :]
            steps = np.arange(1, nc + 1)[None, :, None]
            lo_k = np.maximum(lo_k, u_prev + steps * r_min)
            hi_k = np.minimum(hi_k, u_prev + steps * r_max)
        margin = REACH_MARGIN * np.maximum(1.0, np.maximum(np.abs(lo_k), np.abs(hi_k)))
        w = np.maximum(hi_k - u_bar, u_bar - lo_k) + margin  # (m, nc, nu)
        gaps = np.abs(gp.defects)  # zero for a rollout; a nominal given "along" a path has them
        e = np.zeros((u_bar.shape[0], model.n_states))
        pos = list(model.position)
        for k in range(nc):
            e = np.einsum("mij,mj->mi", np.abs(gp.A[:, k]), e) + np.einsum("mij,mj->mi", np.abs(gp.B[:, k]), w[:, k])
            e = (e + gaps[:, k]) * (1.0 + REACH_MARGIN)
            out[gp.robots, k + 1] = np.sqrt(np.sum(e[:, pos] ** 2, axis=1))
    return out
