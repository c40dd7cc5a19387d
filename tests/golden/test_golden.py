"""The solver's answers on the golden set are those it gave when the set was captured.

``hierarchies.npz`` (written by ``capture.py``) holds hierarchies captured from closed-loop runs
of all four scenarios, from a 60-robot coverage fleet with sparse rows, from the planar
examples, and random hierarchies (some glued into independent blocks of equal shape, so the
batched path and its rank splits run). For every case and solver setting, the solution ``x``
and every level's report (residuals at the level and at the end, ranks, null-space
dimensions, held and dropped rows, hold tolerance, drift bound, the solver that answered) must
match: counts and names exactly, numbers to 1e-12 relative (most are bit-identical; the test
prints how many). A change to the solver that moves any of them fails here, and the failure
names the case, the level and the field.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from capture import FLOAT_FIELDS, INT_FIELDS, TEXT_FIELDS, VARIANTS, answer, fresh_caches, load_cases  # noqa: E402

from hompc import solve_hierarchical  # noqa: E402

META, CASES, ARRAYS = load_cases()
SOURCES = sorted({c["source"] for c, _ in CASES})
RTOL = 1e-12


def _close(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    return np.abs(got - want) <= RTOL * np.maximum(1.0, np.abs(want))


@pytest.mark.parametrize("source", SOURCES)
def test_golden_answers_unchanged(source):
    """Every case of this source: x and every level report as captured (1e-12 relative, counts exact)."""
    identical = total = 0
    for case, tasks in CASES:
        if case["source"] != source:
            continue
        i = case["index"]
        for variant, stored in case["answers"].items():
            fresh_caches()
            got = answer(solve_hierarchical(tasks, **VARIANTS[variant]))
            where = f"case {i} ({source}, {variant})"
            assert got["blocks"] == stored["blocks"], f"{where}: {got['blocks']} blocks, captured {stored['blocks']}"
            for f in TEXT_FIELDS:
                assert got[f] == stored[f], f"{where}: {f} {got[f]} != captured {stored[f]}"
            for f in INT_FIELDS:
                want = ARRAYS[f"h{i}.{variant}.{f}"]
                bad = np.flatnonzero(got[f] != want)
                assert bad.size == 0, f"{where}, level {bad[0]}: {f} = {got[f][bad[0]]}, captured {want[bad[0]]}"
            for f in ("x", "x_global", *FLOAT_FIELDS):
                want = ARRAYS[f"h{i}.{variant}.{f}"]
                assert got[f].shape == want.shape, f"{where}: {f} shape {got[f].shape} != {want.shape}"
                ok = _close(got[f], want)
                if not ok.all():
                    at = np.unravel_index(np.flatnonzero(~ok.reshape(-1))[0], ok.shape)
                    level = f", level {at[0]}" if f != "x" else ""
                    raise AssertionError(f"{where}{level}: {f} = {got[f][at]!r}, captured {want[at]!r}")
                identical += int(np.array_equal(got[f], want))
                total += 1
    assert total > 0, f"no cases of source {source!r}"
    print(f"{source}: {identical} of {total} compared arrays bit-identical")
