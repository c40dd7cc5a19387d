"""The strict-priority hierarchical QP of Section III-A (eqs. 4-13) and the weighted baseline.

Where each equation lives:

===================  ==================================================================
eqs. (4)-(13)        :func:`~hompc.hqp.cascade.cascade`, the level-by-level loop, in
                     :mod:`hompc.hqp.cascade`, with :func:`hompc.solve_hierarchical` around it
eq. (8)              :mod:`hompc.hqp.level_qp`: how one level's QP is solved (closed form,
                     constraint generation, the full QP) and the checks between them
eqs. (9)-(12)        :func:`hompc.qp.level_qp_arrays`, assembled once for every caller
eqs. (5)-(7)         :mod:`hompc.hqp.nullspace`: SVD, certified QR, block-wise first level
eq. (13)             :mod:`hompc.hqp.held`: held rows, the drop test, the strict-priority check
the steps            :mod:`hompc.hqp.block` (one block, 2-D arrays),
                     :mod:`hompc.hqp.stack` (equal independent blocks, stacked) and
                     :mod:`hompc.hqp.sparse` (one large coupled block, sparse; its level
                     QPs by independent components in :mod:`hompc.hqp.components`)
reports              :mod:`hompc.hqp.reports`: solution, per-level reports, ``check_priority``
weighted baseline    :mod:`hompc.hqp.weighted`: :func:`hompc.solve_weighted`
===================  ==================================================================

Equalities of higher levels are kept because every later step moves only inside
``range(N_p)``; inequalities are kept by the held rows. Independent blocks
(:mod:`hompc.blocks`) are solved apart: the same computation in smaller pieces; reports add
the blocks up (residual norms and drift bounds as l2 norms, ranks and null-space dimensions as
sums).
"""

from hompc.hqp.cascade import SPLIT_MIN_COLUMNS, solve_hierarchical
from hompc.hqp.nullspace import null_space
from hompc.hqp.reports import HierarchicalSolution, LevelReport
from hompc.hqp.weighted import TaskReport, WeightedSolution, solve_weighted

__all__ = [
    "LevelReport",
    "HierarchicalSolution",
    "WeightedSolution",
    "TaskReport",
    "SPLIT_MIN_COLUMNS",
    "null_space",
    "solve_hierarchical",
    "solve_weighted",
]
