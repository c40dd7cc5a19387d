"""The command line: checks and figures run and say what they did."""

import hashlib

from hompc.__main__ import main


def test_check_command_reports_agreement(capsys):
    """`python -m hompc check` prints the worst gaps of the backends and the reference."""
    assert main(["check", "--cases", "5"]) == 0
    out = capsys.readouterr().out
    assert "5 cases" in out and "quadprog vs cvxpy" in out and "lexicographic reference" in out


def test_figures_are_deterministic(tmp_path):
    """Two runs of `python -m hompc figures` write byte-identical PNG, SVG, CSV and Markdown files."""

    def digests(folder):
        main(["figures", "--out", str(folder), "--only", "hqp", "multiple-tasks"])
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}

    first = digests(tmp_path / "a")
    second = digests(tmp_path / "b")
    assert first == second
    assert {"hqp_levels.png", "hqp_levels.svg", "fig2_multiple_tasks.svg", "fig2_final_states.md"} <= set(first)
