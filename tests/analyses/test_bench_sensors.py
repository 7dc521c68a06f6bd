"""Runs analyses/bench_sensors.py with tiny sizes into tmp_path (no timing assertions)."""

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "analyses" / "bench_sensors.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_sensors", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_tiny_run_writes_both_tables(bench, tmp_path):
    if bench.valgrind() is None:
        pytest.skip("valgrind is not installed")
    argv = ["--out", str(tmp_path), "--chunk", "40", "--margins-args", "--period 0.005 --gyro-cutoff 30"]
    assert bench.main(argv) == 0
    text = (tmp_path / "bench_sensors.md").read_text()
    assert "| today's loop (true state) |" in text and "| full chain |" in text
    assert "symquad margins --period 0.005 --gyro-cutoff 30 --format json" in text and "| warm |" in text


def test_the_chain_costs_more_per_period_than_the_true_state(bench):
    if bench.valgrind() is None:
        pytest.skip("valgrind is not installed")
    ins = bench.instructions(chunk=40)
    assert ins["chain"] > ins["today"] > 100  # a period is hundreds of instructions at least; filters add
    assert list(ins["counts"]) == list(bench.CHAINS)
    assert ins["ratio"] == pytest.approx(ins["chain"] / ins["today"])


def test_counts_only_prints_the_counts_and_writes_nothing(bench, tmp_path, capsys):
    if bench.valgrind() is None:
        pytest.skip("valgrind is not installed")
    assert bench.main(["--out", str(tmp_path / "out"), "--chunk", "20", "--counts-only"]) == 0
    printed = capsys.readouterr().out
    assert "full chain:" in printed and "today's loop (true state): " in printed
    assert not (tmp_path / "out").exists()
