"""Tests of symquad.report.montecarlo_figures: the figures show the table's numbers."""

import math

import numpy as np
import pytest

from symquad.errors import ParameterError
from symquad.model import presets
from symquad.report.montecarlo_figures import metric_histograms, outcome_figure, save_study_figures
from symquad.sim.batch import METRICS
from symquad.studies.montecarlo import run_study
from symquad.studies.study import Study, default_study


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    return run_study(
        default_study(samples=40, t_final=2.0, seed=2), presets.gibiansky(), cache_dir=tmp_path_factory.mktemp("cache")
    )


def test_histograms_count_the_finite_values_of_each_metric(result):
    fig = metric_histograms(result, bins=12)
    for ax, name in zip(fig.axes, METRICS):
        v = np.asarray(result.columns[name], dtype=float)
        if name == "peak_attitude_error":
            v = np.degrees(v)
        v = v[np.isfinite(v)]
        counts, edges = np.histogram(v, bins=12)
        tops = [p.get_y() + p.get_height() for p in ax.patches[-12:]]  # the stacked bars: success + failure
        assert tops == counts.tolist(), name
        assert ax.patches[-12].get_x() == pytest.approx(edges[0])
    n_inf = int(np.sum(~np.isfinite(result.columns["settling_time"])))
    assert (f"({n_inf} not finite)" in fig.axes[1].get_title()) == (n_inf > 0)


def test_outcome_figure_plots_each_drawn_quantity_against_the_metric(result):
    fig = outcome_figure(result)
    ok = result.success
    y = np.degrees(result.columns["peak_attitude_error"])
    for ax, name in zip(fig.axes, result.study.drawn):
        x = result.columns[name] * (180 / math.pi if name.startswith("w") else 1.0)
        good, bad = ax.lines[:2]
        assert np.allclose(good.get_xdata(), x[ok]) and np.allclose(bad.get_xdata(), x[~ok])
        assert np.allclose(good.get_ydata(), y[ok]) and np.allclose(bad.get_ydata(), y[~ok])
    with pytest.raises(ParameterError, match="metric"):
        outcome_figure(result, "peak")


def test_figures_are_written(result, tmp_path):
    names = [p.name for p in save_study_figures(result, tmp_path, dpi=30)]
    assert names == ["metrics.png", "outcomes.png"]
    empty = type(result)(Study(samples=2), result.params, result.columns, result.units)
    with pytest.raises(ParameterError, match="draws no quantity"):
        outcome_figure(empty)


def test_a_cascade_studys_outcomes_are_its_tracking_errors(tmp_path):
    from symquad.studies.study import load_study

    f = tmp_path / "study.toml"
    f.write_text(
        'controller = "cascade"\nsamples = 12\nt_final = 2.0\nhold = [1.0, 0.0, 10.0]\n[vary]\nFx = "normal:0.2"\n'
    )
    res = run_study(load_study(f), presets.gibiansky(), cache_dir=tmp_path / "cache")
    fig = outcome_figure(res, "max_position_error")
    ok = res.success
    good, bad = fig.axes[0].lines[:2]
    y = np.asarray(res.columns["max_position_error"], dtype=float)
    assert np.allclose(good.get_ydata(), y[ok]) and np.allclose(bad.get_ydata(), y[~ok])
    assert [p.name for p in save_study_figures(res, tmp_path / "out", dpi=30)] == ["metrics.png", "outcomes.png"]
    with pytest.raises(ParameterError, match="max_position_error"):
        outcome_figure(res, "peak")
