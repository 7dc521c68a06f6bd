"""Runs analyses/bench_cascade.py in its quick mode into tmp_path (no timing assertions)."""

import importlib.util
import re
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "analyses" / "bench_cascade.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_cascade", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_quick_run_writes_the_counts_and_the_monte_carlo(bench, tmp_path):
    if bench._instructions.valgrind() is None:
        pytest.skip("valgrind is not installed")
    assert bench.main(["--quick", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "bench_cascade.md").read_text()
    for needle in (
        "closed-loop step, compiled `cl_rollout`",
        "batch driver's step with its monitor",
        "monitor keeping its state",
        "evaluates the law again",
        "16 flights of the report's mission",
        "PID study runs:",
        "| cascade 1 |",
        "Outcome:",
    ):
        assert needle in text, needle
    # the counts are positive, the lean monitor costs less than the one that evaluates the law again
    lean = int(re.search(r"\| (\d+) \(lean\)", text).group(1))
    law = int(re.search(r"\| \| (\d+) \(\+\d+ % per step", text).group(1))
    assert 0 < lean < law
    # every flight of the quick Monte Carlo has a status
    outcome = r"(?:ok|not_settled|saturated|left_envelope|diverged|numerical_failure) (\d+)"
    counts = [int(v) for v in re.findall(outcome, text.split("Outcome:")[1].split(".")[0])]
    assert sum(counts) == 16


def test_the_argument_checks(bench, tmp_path):
    with pytest.raises(SystemExit):
        bench.main(["--out", str(tmp_path), "--samples", "0"])
    assert not (tmp_path / "bench_cascade.md").exists()
