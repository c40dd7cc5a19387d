"""The solver's answers on the golden set are those it gave when the set was captured.

``hierarchies.npz`` (written by ``capture.py``) holds hierarchies captured from closed-loop runs
of all four scenarios, from a 60-robot coverage fleet with sparse rows, from the planar
examples, and random hierarchies (some glued into independent blocks of equal shape, so the
batched path and its rank splits run). For every case and solver setting, the solution ``x``
and every level's report (residuals at the level and at the end, ranks, null-space
dimensions, held and dropped rows, hold tolerance, drift bound, the solver that answered) must
match the reference of this kind of machine: counts and names exactly, numbers to 1e-12
relative (most are bit-identical; the test prints how many). A change to the solver that moves
any of them fails here, and the failure names the case, the level and the field.

The last bits depend on the CPU (see ``capture.py``), so each kind of machine has its own
reference. On a machine without one, the answers are compared with a reference across machines
(one of the current ``ANSWERS_VERSION`` if there is one): counts exactly, numbers to
``CROSS_MACHINE_RTOL``, solver names free; the test says so. A reference of an older version
(captured before a change that moved the answers by round-off) is used only that way.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from capture import (  # noqa: E402
    ANSWERS_VERSION,
    CROSS_MACHINE_RTOL,
    FLOAT_FIELDS,
    INT_FIELDS,
    TEXT_FIELDS,
    VARIANTS,
    answer,
    cross_reference,
    fresh_caches,
    load_cases,
    machine,
    reference_for,
    references,
)

from hompc import solve_hierarchical  # noqa: E402

META, CASES, _ = load_cases()
SOURCES = sorted({c["source"] for c, _ in CASES})
RTOL = 1e-12
REFS = references()
HERE = machine()
MINE = reference_for(HERE, REFS)


def _close(got: np.ndarray, want: np.ndarray, rtol: float) -> np.ndarray:
    return np.abs(got - want) <= rtol * np.maximum(1.0, np.abs(want))


@pytest.mark.parametrize("source", SOURCES)
def test_golden_answers_unchanged(source):
    """Every case of this source: x and every level report as this machine's reference has them."""
    ref = MINE if MINE is not None else cross_reference(REFS)
    strict = MINE is not None
    rtol = RTOL if strict else CROSS_MACHINE_RTOL
    identical = total = 0
    for case, tasks in CASES:
        if case["source"] != source:
            continue
        i = case["index"]
        for variant, stored in ref["answers"][i].items():
            fresh_caches()
            got = answer(solve_hierarchical(tasks, **VARIANTS[variant]))
            where = f"case {i} ({source}, {variant}) against {ref['label']}"
            assert got["blocks"] == stored["blocks"], f"{where}: {got['blocks']} blocks, captured {stored['blocks']}"
            for f in TEXT_FIELDS if strict else ("name",):
                assert got[f] == stored[f], f"{where}: {f} {got[f]} != captured {stored[f]}"
            for f in INT_FIELDS:
                want = ref["arrays"][f"h{i}.{variant}.{f}"]
                bad = np.flatnonzero(got[f] != want)
                assert bad.size == 0, f"{where}, level {bad[0]}: {f} = {got[f][bad[0]]}, captured {want[bad[0]]}"
            for f in ("x", "x_global", *FLOAT_FIELDS):
                want = ref["arrays"][f"h{i}.{variant}.{f}"]
                assert got[f].shape == want.shape, f"{where}: {f} shape {got[f].shape} != {want.shape}"
                ok = _close(got[f], want, rtol)
                if not ok.all():
                    at = np.unravel_index(np.flatnonzero(~ok.reshape(-1))[0], ok.shape)
                    level = f", level {at[0]}" if f != "x" else ""
                    raise AssertionError(f"{where}{level}: {f} = {got[f][at]!r}, captured {want[at]!r}")
                identical += int(np.array_equal(got[f], want))
                total += 1
    assert total > 0, f"no cases of source {source!r}"
    how = (
        ""
        if strict
        else (
            f" (no reference of answers version {ANSWERS_VERSION} for this machine {HERE}:"
            f" compared across machines to {rtol:g})"
        )
    )
    print(f"{source}: {identical} of {total} compared arrays bit-identical to {ref['label']}{how}")


def test_every_reference_covers_every_case():
    """Each machine's reference answers every case and variant of the set, with the same fields."""
    for ref in REFS:
        assert set(ref["answers"]) == {c["index"] for c, _ in CASES}, ref["label"]
        for c, _ in CASES:
            assert set(ref["answers"][c["index"]]) == set(c["answers"]), (ref["label"], c["index"])


def test_the_reference_is_chosen_by_machine():
    """The first set by its CPU; a machine's own file by its whole description; else none (and a
    reference of an older answers version never)."""
    current = [r["version"] == ANSWERS_VERSION for r in REFS]
    first = {"cpu": REFS[0]["machine"]["cpu"], "blas_kernels": ["?"], "simd": []}
    assert reference_for(first, REFS) is (REFS[0] if current[0] else None)
    for ref, now in zip(REFS[1:], current[1:]):
        assert reference_for(ref["machine"], REFS) is (ref if now else None), ref["label"]
    assert reference_for({"cpu": "a CPU never seen", "blas_kernels": [], "simd": []}, REFS) is None
    assert any(current), "no reference holds the current answers: capture one (capture.py --this-machine)"


def test_an_older_answers_version_is_compared_across_machines_only():
    """A reference captured before the answers moved is never strict, even on its own machine."""
    here = {"cpu": "X", "blas_kernels": ["k"], "simd": []}
    first = {"machine": {"cpu": "X"}, "version": ANSWERS_VERSION - 1, "label": "first"}
    old = {"machine": here, "version": ANSWERS_VERSION - 1, "label": "old"}
    now = {"machine": {"cpu": "Y", "blas_kernels": [], "simd": []}, "version": ANSWERS_VERSION, "label": "now"}
    refs = [first, old, now]
    assert reference_for(here, refs) is None  # its own file is of an older version
    assert reference_for({"cpu": "X", "blas_kernels": [], "simd": []}, refs) is None  # the first set too
    assert reference_for(now["machine"], refs) is now
    assert cross_reference(refs) is now  # the others compare with a current reference
    assert cross_reference([first, old]) is first  # or, without one, with the first set
