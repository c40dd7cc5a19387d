"""Dense backend: eqs. (9)-(12) assembled as matrices and solved by a dense dual active set.

Every dense QP of the solver goes through :func:`dense_qp`: the backend's level and weighted QPs
and the direct calls of the fast paths (:mod:`hompc.hqp.level_qp`, :mod:`hompc.hqp.components`).
Two dual active-set solvers of strictly convex dense QPs stand behind it, both exact up to
round-off (see below for how closely they agree):

1. **DAQP** (Arnstroem, Bemporad, Axehill), with tight tolerances (:data:`DAQP_OPTIONS`). It has an
   iteration limit and detects its own cycling, so it always returns, with an exit flag.
2. **quadprog** (Goldfarb-Idnani), only when DAQP stops without an answer, or with one that violates
   the rows by more than :data:`ANSWER_TOL`. quadprog has no iteration limit: on a degenerate QP
   (more rows active at the optimum than have a positive multiplier) its active set can cycle
   without end inside one call. Four circle-swap trajectories met such a QP in December 2026, an
   18-variable one (200-robot omni swap), a 72-variable one with 63 rows (50-robot mixed swap, kept
   as ``tests/data/quadprog_cycling_qp.npz``: DAQP solves it in 24 iterations) and two more. So it
   runs in a worker process (forked once, when first needed) with a time limit per call
   (:func:`quadprog_seconds`); a call that does not finish gets the worker killed and is reported,
   never waited for.

Measured by ``python -m hompc bench dense`` (``bench/dense.json``: every dense QP of one run each,
best of 3 solves, ``OPENBLAS_NUM_THREADS=1``, this 2-core AMD EPYC with AVX-512): on the small QPs of
the paper's scenarios DAQP with its check of the answer takes longer than quadprog, 1.66 (V-A1)
and 1.57 (V-B1) times, 5-7 us more per QP, the Python calls of the check; 1.11 on V-B2 and 1.03
on the 20-robot mixed swap; 0.64 on the 40-robot omni swap, whose QPs are larger. That is the price
of an iteration limit, under 2 % of a V-A1 run. Over whole circle swaps quadprog answered 3 of 5,613
dense QPs (20 mixed robots), 78 of 33,323 (50 mixed: 71 DAQP answers refused by the check, 7
"infeasible"), 2 of 3,660 (40 omni) and 41 of 37,300 (100 omni: 32 DAQP cycling, 9 refused). (At DAQP's default
tolerances it also answers where it cycles at tight ones, but on a captured 35-variable QP that
answer violated rows by 5e-9 and, with ``sigma = 1e-6`` in the cost, lay 2 % from the optimum.)
Where both answer, they agree to about 2e-9 (relative) on most QPs. On the degenerate ones, where
``sigma`` is the only curvature in some directions and a row's multiplier is up to 100, they can
differ by up to 3e-6: there a violation of 1e-14 (quadprog's round-off) moves the minimiser by
about that much, so neither answer is closer to the optimum than the QP's conditioning allows.

A failure is an exception: :class:`~hompc.backends.QPInfeasible` when the solvers found the rows
inconsistent (the solver layer then widens its hold margin), :class:`~hompc.backends.QPFailure`
otherwise; both messages name the two solvers' outcomes and the QP's sizes.

Capabilities: dense only; no warm start; equality rows native (DAQP) or via ``meq`` (quadprog).
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import time

import daqp
import numpy as np
import quadprog

from hompc.backends import QPFailure, QPInfeasible
from hompc.backends.daqp_backend import DAQP_INF, EQUALITY, EXIT_FLAGS
from hompc.qp import LevelProblem, WeightedProblem, level_qp_matrices, weighted_qp_matrices

__all__ = [
    "ANSWER_TOL",
    "DAQP_OPTIONS",
    "QuadprogBackend",
    "dense_qp",
    "quadprog_arguments",
    "quadprog_seconds",
    "solve_dense_qp",
]

DAQP_OPTIONS = dict(primal_tol=1e-10, dual_tol=1e-12, eps_prox=0.0)
"""The settings of DAQP. Tight primal and dual tolerances (its default primal one, 1e-6, let an answer
violate rows by 5e-9, which ``sigma = 1e-6`` turned into a 2 % move of the optimum), and no proximal
regularisation: by default DAQP regularises a Hessian it finds near singular and then answers the
regularised QP. On the weighted QPs of V-A2 with ``sigma = 1e-12`` (eigenvalues of ``Q`` from 1e-12
to 1) that answer was up to 100 % off quadprog's; without it DAQP refuses ("non-convex") and
quadprog, whose factorisation copes, answers."""

ANSWER_TOL = 1e-9
"""Largest violation of a row (relative to ``max(1, |bound|)``) a DAQP answer may have, and largest
distance beyond a row's bound (relative to ``max(1, |x|)``); else quadprog decides. The distance
matters for short rows: on a QP of the 20-robot mixed swap DAQP left three rows of norm 4e-9 (held
rows that barely touch the free directions) out of account, violating them by only 4e-10 but lying
0.1 beyond their bounds, an answer 13 % from quadprog's."""


def quadprog_seconds(n: int, m: int) -> float:
    """How long quadprog may take on ``n`` variables and ``m`` rows before its call counts as cycling.

    Its dual active set costs about 1.7 ns per unit of ``n^2 m`` here (measured on the circle
    swaps' component QPs); the limit allows ten times that, plus two seconds (a new worker's fork,
    the round trip through its pipes).
    """
    return 2.0 + 1.7e-8 * n * n * (m + 1)


def dense_qp(Q, p, G, h, E=None, f=None) -> tuple[np.ndarray, str]:
    """``argmin 1/2 xi^T Q xi + p^T xi`` s.t. ``G xi <= h``, ``E xi = f``, and who answered.

    DAQP first, quadprog (time-limited) when DAQP gives no acceptable answer; see the module.

    Returns:
        ``(xi, "daqp")`` or ``(xi, "quadprog")``.

    Raises:
        QPInfeasible: the rows are inconsistent (quadprog says so, after DAQP failed).
        QPFailure: any other failure, including quadprog running past :func:`quadprog_seconds`.
    """
    Q = 0.5 * (Q + Q.T)
    p = np.asarray(p, dtype=float)
    n = Q.shape[0]
    meq = 0 if E is None else E.shape[0]
    m = meq + G.shape[0]
    if meq:
        A = np.vstack([E, G])
        upper = np.concatenate([f, h])
    else:
        A, upper = G, h
    A = np.ascontiguousarray(A, dtype=float)
    upper = np.asarray(upper, dtype=float)
    xi, note = _daqp(Q, p, A, upper, meq)
    if xi is not None:
        return xi, "daqp"
    sizes = f"n={n}, {meq} equalities, {G.shape[0]} inequalities"
    kind, value = _quadprog_limited(quadprog_arguments(Q, p, A, upper, meq), quadprog_seconds(n, m))
    if kind == "x":
        return value, "quadprog"
    msg = f"{note}; quadprog: {value} ({sizes})"
    if "inconsistent" in value:
        raise QPInfeasible(msg)
    raise QPFailure(msg)


def quadprog_arguments(Q, p, A, upper, meq: int) -> tuple:
    """``quadprog.solve_qp``'s arguments for ``A[:meq] xi = upper[:meq]``, ``A[meq:] xi <= upper[meq:]``.

    quadprog minimises ``1/2 x^T Q x - a^T x`` s.t. ``C^T x >= b``, its first ``meq`` rows equalities.
    """
    if A.shape[0] == 0:
        return (Q, -p)
    Cq = -A.T
    bq = -upper
    if meq:
        Cq[:, :meq] *= -1.0
        bq[:meq] *= -1.0
    return (Q, -p, np.ascontiguousarray(Cq), bq, meq)


def solve_dense_qp(Q, p, G, h, E=None, f=None) -> np.ndarray:
    """:func:`dense_qp` without the solver's name."""
    return dense_qp(Q, p, G, h, E, f)[0]


def _daqp(Q, p, A, upper, meq: int) -> tuple[np.ndarray | None, str]:
    """DAQP on ``A[:meq] xi = upper[:meq]``, ``A[meq:] xi <= upper[meq:]``: ``(xi, "")`` or ``(None, why not)``."""
    m = A.shape[0]
    lower = np.full(m, -DAQP_INF)
    sense = np.zeros(m, dtype=np.int32)
    if meq:
        lower[:meq] = upper[:meq]
        sense[:meq] = EQUALITY
    x, _fval, flag, info = daqp.solve(Q, p, A, upper, lower, sense, **DAQP_OPTIONS)
    if flag < 1:
        return (
            None,
            f"daqp: exit flag {flag} ({EXIT_FLAGS.get(flag, 'unknown')}) after {info['iterations']} iterations",
        )
    x = np.asarray(x, dtype=float)
    if not np.isfinite(x).all():
        return None, "daqp: non-finite answer"
    if m:  # each row within ANSWER_TOL of its bound, relative to max(1, |bound|) and, as a distance, to max(1, |x|)
        excess = A @ x
        excess -= upper
        if meq:
            np.abs(excess[:meq], out=excess[:meq])
        if excess.max() > 0.0:  # rows on the wrong side, most by round-off
            reach = max(1.0, np.abs(x).max()) * np.sqrt(np.einsum("ij,ij->i", A, A))
            limit = ANSWER_TOL * np.minimum(np.maximum(1.0, np.abs(upper)), reach)
            if np.any(excess > limit):
                k = int(np.argmax(excess - limit))
                return None, (
                    f"daqp: answer violates row {k} by {excess[k]:.2g} (bound {upper[k]:.3g}, "
                    f"{excess[k] / max(reach[k], 1e-300):.2g} beyond it relative to max(1, |x|))"
                )
    return x, ""


def _quadprog_limited(args: tuple, seconds: float) -> tuple[str, object]:
    """``quadprog.solve_qp(*args)`` in the worker process (:class:`_Worker`), given up after ``seconds``.

    Returns ``("x", answer)`` or ``("error", message)``. Without ``os.fork`` (not POSIX) the
    call runs in this process, without a limit.
    """
    if not hasattr(os, "fork"):
        return _quadprog_call(args)
    return _WORKER.solve(args, seconds)


class _Worker:
    """A child process that runs quadprog on the QPs it is sent, one at a time.

    Forked when first needed (and again in a process forked from this one), so a call costs a
    round trip through two pipes (about 0.1 ms for these sizes) instead of a fork (4 ms in a
    process of 400 MB, measured). A call that runs past its limit gets the worker killed; the
    next call forks a new one. The worker ends when this process closes its pipe.
    """

    def __init__(self) -> None:
        self.pid = None
        self.owner = None
        self.send_fd = self.recv_fd = -1

    def solve(self, args: tuple, seconds: float) -> tuple[str, object]:
        if self.pid is None or self.owner != os.getpid():
            self._start()
        deadline = time.monotonic() + seconds
        try:
            _send(self.send_fd, pickle.dumps(args, protocol=pickle.HIGHEST_PROTOCOL))
            reply = _receive(self.recv_fd, deadline)
        except OSError:
            reply = None
        if reply is None:
            late = time.monotonic() >= deadline
            self._stop()
            if late:
                return "error", f"did not finish within {seconds:.3g} s (it has no iteration limit: cycling)"
            return "error", "its worker process ended without an answer"
        return pickle.loads(reply)

    def _start(self) -> None:
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the worker: serve until the pipe closes, then leave without the parent's exit code
            try:
                os.close(down_w)
                os.close(up_r)
                _serve(down_r, up_w)
            finally:
                os._exit(0)
        os.close(down_r)
        os.close(up_w)
        self.pid, self.owner, self.send_fd, self.recv_fd = pid, os.getpid(), down_w, up_r

    def _stop(self) -> None:
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(self.pid, 0)
        os.close(self.send_fd)
        os.close(self.recv_fd)
        self.pid = None


_WORKER = _Worker()


def _serve(read_fd: int, write_fd: int) -> None:
    """The worker's loop: a QP's arguments in, ``_quadprog_call``'s reply out, until end of input."""
    while True:
        message = _receive(read_fd, None)
        if message is None:
            return
        _send(write_fd, pickle.dumps(_quadprog_call(pickle.loads(message)), protocol=pickle.HIGHEST_PROTOCOL))


def _send(fd: int, data: bytes) -> None:
    """One message: its length (8 bytes) and its bytes."""
    view = memoryview(len(data).to_bytes(8, "little") + data)
    while view:
        view = view[os.write(fd, view) :]


def _receive(fd: int, deadline: float | None) -> bytes | None:
    """One message of :func:`_send`, or ``None`` at end of input or past ``deadline`` (monotonic time)."""
    head = _read_exactly(fd, 8, deadline)
    if head is None:
        return None
    return _read_exactly(fd, int.from_bytes(head, "little"), deadline)


def _read_exactly(fd: int, size: int, deadline: float | None) -> bytes | None:
    chunks, left = [], size
    while left:
        if deadline is not None:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                return None
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _quadprog_call(args: tuple) -> tuple[str, object]:
    try:
        x = quadprog.solve_qp(*args)[0]
    except ValueError as exc:
        return "error", str(exc)
    if not np.isfinite(x).all():
        return "error", "non-finite answer"
    return "x", x


class QuadprogBackend:
    """Eqs. (9)-(12) as dense matrices, solved by :func:`dense_qp` (DAQP, quadprog behind it)."""

    name = "quadprog"
    capabilities = "dense dual active set (DAQP, then quadprog time-limited); exact; no warm start"

    def __init__(self) -> None:
        self.last_solver = ""

    def solve_level(self, prob: LevelProblem) -> tuple[np.ndarray, np.ndarray]:
        Q, p, C_hat, d_hat = level_qp_matrices(prob)
        xi, self.last_solver = dense_qp(Q, p, C_hat, d_hat)
        return xi[: prob.nz], xi[prob.nz :]

    def solve_weighted(self, prob: WeightedProblem) -> np.ndarray:
        Q, p, G, h, E, f = weighted_qp_matrices(prob)
        xi, self.last_solver = dense_qp(Q, p, G, h, E, f)
        return xi
