"""``hompc bench versus``: this checkout beside another commit, both at once, in a temporary worktree."""

import subprocess
from pathlib import Path

import pytest

from hompc.bench.versus import bench_versus, format_versus
from hompc.errors import HompcError

ROOT = Path(__file__).resolve().parents[1]


def _worktrees() -> int:
    out = subprocess.run(["git", "-C", str(ROOT), "worktree", "list"], capture_output=True, text=True, check=True)
    return len(out.stdout.splitlines())


def test_both_sides_run_and_the_worktree_is_removed():
    before = _worktrees()
    records = bench_versus("HEAD", [(3, "omni")], steps=2, repeats=2)
    assert _worktrees() == before
    (rec,) = records
    assert (rec["n_r"], rec["fleet"], rec["steps"], rec["against_rev"]) == (3, "omni", 2, "HEAD")
    assert len(rec["against_commit"]) == 40
    assert rec["repeats"] == 2 and len(rec["this"]["runs"]) == len(rec["against"]["runs"]) == 2
    this, other = rec["this"], rec["against"]
    assert Path(this["hompc_file"]).resolve().is_relative_to(ROOT)
    assert not Path(other["hompc_file"]).resolve().is_relative_to(ROOT)
    for side in (this, other):
        assert 0 < side["median_ms"] <= side["p95_ms"] <= side["max_ms"]
    assert "this checkout / HEAD" in format_versus(records)


def test_an_unknown_revision_is_a_clear_error():
    with pytest.raises(HompcError, match="no-such-revision"):
        bench_versus("no-such-revision", [(3, "omni")], steps=1)


def test_repeats_below_one_are_refused():
    with pytest.raises(HompcError, match="repeats"):
        bench_versus("HEAD", [(3, "omni")], steps=1, repeats=0)
