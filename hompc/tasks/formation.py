"""Formation control, eq. (25): desired distances between robot pairs."""

from __future__ import annotations

import numpy as np

from hompc.errors import TaskError
from hompc.linearisation import LinearisationPoint
from hompc.task import Task
from hompc.tasks.base import (
    FleetTask,
    Scatter,
    Selection,
    all_pairs,
    cached,
    resolve_pairs,
    resolve_robots,
    rows_task,
)

__all__ = ["Formation", "FORMATION_FORMS"]

FORMATION_FORMS = ("norm", "squared")


class Formation(FleetTask):
    """Keep pair distances ``||r_i - r_j|| = d_ij``, eq. (25), as equalities.

    With ``delta_bar = r_bar_{i,k} - r_bar_{j,k}`` and ``delta~ = r~_{i,k} - r~_{j,k}``::

        norm:     delta_bar^T delta~ / ||delta_bar|| = d_ij - ||delta_bar||      (eq. 25, default)
        squared:  2 delta_bar^T delta~               = d_ij^2 - ||delta_bar||^2

    The ``norm`` form is the first-order expansion of the distance, the
    ``squared`` form that of the squared distance; they share the fixed point
    ``||delta|| = d_ij``. When two nominal positions coincide the direction is
    undefined and the ``norm`` form uses the x axis.

    Args:
        distances: ``{(i, j): d_ij}`` or a sequence of ``(i, j, d_ij)`` [m].
        form: ``"norm"`` or ``"squared"``.
        steps, name: see :class:`~hompc.tasks.base.FleetTask`.

    Shapes: ``A`` in R^{(P q) x n}, ``b`` in R^{P q}; rows ordered pair, step.
    """

    needs_position = True
    default_name = "formation"

    def __init__(self, distances, *, form: str = "norm", steps=None, name: str | None = None) -> None:
        super().__init__(robots=None, steps=steps, name=name)
        if form not in FORMATION_FORMS:
            raise TaskError(f"task {self.name!r}: unknown form {form!r}; use one of {FORMATION_FORMS}")
        items = list(distances.items()) if isinstance(distances, dict) else [((a, b), d) for a, b, d in distances]
        if not items:
            raise TaskError(f"task {self.name!r}: no pair distances given")
        self.pairs = np.array([[int(a), int(b)] for (a, b), _ in items])
        self.distances = np.array([float(d) for _, d in items])
        if np.any(~np.isfinite(self.distances)) or np.any(self.distances < 0):
            raise TaskError(f"task {self.name!r}: distances must be finite and >= 0, got {self.distances.tolist()}")
        self.form = form

    @classmethod
    def from_shape(cls, robots, shape, *, edges=None, **kwargs) -> Formation:
        """Formation of ``robots`` holding the pair distances of a template ``shape`` (m, 2).

        ``edges`` lists template index pairs; default all pairs (a rigid shape).
        """
        robots = np.asarray(robots, dtype=int)
        shape = np.asarray(shape, dtype=float)
        if shape.shape != (robots.size, 2):
            raise TaskError(
                f"formation shape must be ({robots.size}, 2) for robots {robots.tolist()}, got {shape.shape}"
            )
        edges = all_pairs(np.arange(robots.size)) if edges is None else np.asarray(edges, dtype=int)
        dist = np.linalg.norm(shape[edges[:, 0]] - shape[edges[:, 1]], axis=1)
        return cls([(robots[a], robots[b], d) for (a, b), d in zip(edges, dist)], **kwargs)

    pairs = Selection("(P, 2) robot pairs, one per distance.")

    def select_robots(self, fleet) -> np.ndarray:
        return resolve_robots(np.unique(self.pairs), fleet, self.name)

    def check(self, fleet, horizon, robots) -> None:
        resolve_pairs(self.pairs, fleet, self.name)

    def rows(self, point: LinearisationPoint) -> Task:
        lay = point.layout
        pattern, index_i, index_j = cached(self.cache(lay), "rows", lambda: self._structure(lay))
        delta = point.positions[index_i] - point.positions[index_j]  # (P, q, 2)
        norm = np.linalg.norm(delta, axis=-1)
        target = np.broadcast_to(self.distances[:, None], norm.shape)
        if self.form == "norm":
            degenerate = norm < 1e-9
            unit = np.where(
                degenerate[..., None], np.array([1.0, 0.0]), delta / np.where(degenerate, 1.0, norm)[..., None]
            )
            coef, b = unit, target - norm
        else:
            coef, b = 2.0 * delta, target**2 - norm**2
        A = pattern(np.concatenate([coef.ravel(), -coef.ravel()]))
        return rows_task(self.name, lay.n, A=A, b=b.ravel())

    def _structure(self, lay):
        """Scatter pattern of the rows (pair, step) and the indices of the two robots' positions."""
        steps = self.select_steps(lay.horizon)
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        shape = (i.size, steps.size, 2)
        n_rows = i.size * steps.size
        rows = np.broadcast_to(np.arange(n_rows).reshape(shape[:2])[..., None], shape)
        pattern = Scatter(
            n_rows,
            lay.n,
            np.concatenate([rows.ravel(), rows.ravel()]),
            np.concatenate([lay.position_columns[i][:, steps].ravel(), lay.position_columns[j][:, steps].ravel()]),
        )
        return pattern, (i[:, None], steps[None, :]), (j[:, None], steps[None, :])
