"""Tests of symquad.studies.study: studies as data, seeded draws, clipping to valid values."""

import math

import numpy as np
import pytest

from symquad.errors import ParameterError
from symquad.model import presets
from symquad.model.params import QuadParams
from symquad.studies.study import (
    QUANTITIES,
    Spread,
    Study,
    default_study,
    draw,
    load_study,
    parse_spread,
    sample_params,
    sample_values,
    study_from_dict,
)

P = presets.gibiansky()


def test_a_sample_is_its_seed_and_index_alone():
    s = Study((Spread("mass", "uniform", 0.1), Spread("tau_dx", "normal", 2e-3, relative=False)), samples=50, seed=9)
    whole = draw(s, P)
    for start, stop in ((0, 7), (7, 30), (30, 50)):
        part = draw(s, P, start, stop)
        assert np.array_equal(part.params, whole.params[start:stop])
        assert np.array_equal(part.disturbances, whole.disturbances[start:stop])
    # the documented rule, written out: one number per spread, in the order of QUANTITIES
    for i in (0, 17, 49):
        rng = np.random.default_rng(np.random.SeedSequence([9, i]))
        u_mass, u_tau = rng.uniform(-1, 1), rng.standard_normal()
        assert whole.values["mass"][i] == P.mass * (1 + 0.1 * u_mass)
        assert whole.values["tau_dx"][i] == 2e-3 * u_tau
    other = draw(Study(s.spreads, samples=50, seed=10), P)
    assert not np.array_equal(other.params, whole.params)


def test_distributions_have_their_moments():
    n = 4000
    s = Study(
        (
            Spread("mass", "uniform", 0.2),
            Spread("k", "normal", 0.05),
            Spread("Fz", "normal", 0.3, False),
            Spread("Ki", "choice", values=(1.0, 2.0, 4.0)),
        ),
        samples=n,
        seed=1,
    )
    d = draw(s, P)
    m = d.values["mass"]
    assert m.min() >= 0.8 * P.mass and m.max() <= 1.2 * P.mass
    # uniform on +-20 %: mean nominal, standard deviation 0.2 / sqrt(3) of it (5 sigma bounds)
    assert abs(m.mean() - P.mass) < 5 * 0.2 * P.mass / math.sqrt(3 * n)
    assert m.std() == pytest.approx(0.2 * P.mass / math.sqrt(3), rel=0.05)
    assert d.values["k"].std() == pytest.approx(0.05 * P.k, rel=0.05)
    assert abs(d.values["Fz"].mean()) < 5 * 0.3 / math.sqrt(n) and d.values["Fz"].std() == pytest.approx(0.3, rel=0.05)
    counts = np.array([np.sum(d.values["Ki"] == v) for v in (1.0, 2.0, 4.0)])
    assert np.all(np.abs(counts - n / 3) < 5 * math.sqrt(n * (1 / 3) * (2 / 3)))
    assert np.array_equal(d.gains[:, 2], d.values["Ki"]) and np.all(d.gains[:, :2] == [4.0, 3.0])


def test_draws_are_clipped_to_valid_plants_and_match_the_plant_they_describe():
    wild = tuple(Spread(n, "normal", 0.6) for n in ("mass", "Ixx", "Iyy", "Izz", "k", "b", "w_max", "arm_length"))
    s = Study(
        wild
        + (
            Spread("kd", "normal", 1.0, False),
            Spread("theta0", "normal", 3.0, False),
            Spread("Kp", "normal", 5.0, False),
        ),
        samples=300,
        seed=3,
        design="plant",
    )
    d = draw(s, P)
    v = d.values
    assert v["kd"].min() == 0.0 and v["Kp"].min() == 0.0 and np.abs(v["theta0"]).max() < math.radians(89)
    for i in range(len(d.index)):
        plant = sample_params(P, {n: v[n][i] for n in v})  # a QuadParams validates every field
        assert np.array_equal(plant.to_vector(), d.params[i])  # the vectorised rows are that plant
        assert d.controller_params[i] == plant
        assert plant.max_thrust > plant.weight
    assert np.any(v["Izz"] < P.Izz * 0.99)  # clipping happened and it did not clip everything


def test_spread_text_and_toml(tmp_path):
    for text in ("mass=uniform:10%", "tau_dx=normal:0.001", "Ki=choice:5.5,40"):
        assert parse_spread(text).spec() == text
    f = tmp_path / "study.toml"
    f.write_text(
        'samples = 12\nseed = 4\nt_final = 2.0\nkick = 30.0\ndesign = "plant"\n'
        '[vary]\nmass = "normal:5%"\nIzz = {dist = "uniform", width = 0.02, relative = true}\n'
        'wz0 = "choice:0.0"\n[success]\nsettle_tol_deg = 2.0\nmax_saturation = 0.1\n'
    )
    s = load_study(f)
    assert (s.samples, s.seed, s.t_final, s.design) == (12, 4, 2.0, "plant")
    assert s.drawn == ("mass", "Izz", "wx0", "wy0", "wz0")  # the order of QUANTITIES, wz0 overridden by [vary]
    assert s.spreads[2] == Spread("wx0", "uniform", math.radians(30.0), False)
    assert s.spreads[4].values == (0.0,)
    assert s.success.settle_tol == pytest.approx(math.radians(2.0)) and s.success.max_saturation == 0.1
    assert sample_values(s, P, 3)["wz0"] == 0.0


@pytest.mark.parametrize(
    "data, match",
    [
        ({"sample": 3}, "unknown study keys"),
        ({"vary": {"masss": "uniform:1%"}}, "quantity"),
        ({"vary": {"mass": "gauss:1%"}}, "distribution"),
        ({"vary": {"mass": "uniform:ten"}}, "not a number"),
        ({"vary": {"mass": "normal:-1"}}, "width"),
        ({"samples": 0}, "samples"),
        ({"design": "robust"}, "design"),
        ({"success": {"settle_by_s": 1}}, "success"),
    ],
)
def test_bad_studies_name_what_is_wrong(data, match):
    with pytest.raises(ParameterError, match=match):
        study_from_dict(data)


def test_default_study_is_the_papers_kick_with_ten_percent_spread():
    s = default_study()
    assert set(s.drawn) == {"mass", "Ixx", "Iyy", "Izz", "k", "b", "wx0", "wy0", "wz0"}
    assert all(sp.width == 0.1 and sp.relative for sp in s.spreads if sp.name in ("mass", "k"))
    assert s.spreads[-1].width == pytest.approx(math.radians(300.0)) and len(QUANTITIES) == 62  # +6 sensor +26 cascade
    assert isinstance(sample_params(P, sample_values(s, P, 0)), QuadParams)


def test_the_documented_study_reads_as_documented():
    import re
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    docs = [root / "README.md", root / "docs" / "montecarlo.md"]  # the study's documentation moved to docs/
    text = "\n".join(p.read_text(encoding="utf-8") for p in docs if p.exists())
    (block,) = [b for b in re.findall(r"```toml\n(.*?)```", text, re.S) if "[success]" in b]
    s = study_from_dict(tomllib.loads(block))
    assert s.drawn == ("mass", "wx0", "wy0", "wz0", "tau_dx") and s.samples == 1000 and s.design == "nominal"
    assert s.success.settle_tol == pytest.approx(math.radians(1.0)) and s.success.max_saturation == 0.5


def test_the_period_is_period_in_toml_and_controller_dt_is_its_deprecated_alias(tmp_path):
    f = tmp_path / "study.toml"
    f.write_text("period = 0.01\n")
    assert load_study(f).period == 0.01 and Study().period == 0.005
    f.write_text("controller_dt = 0.002\n")
    with pytest.warns(DeprecationWarning, match="controller_dt is deprecated, use period"):
        s = load_study(f)
    assert s.period == 0.002
    with pytest.warns(DeprecationWarning, match="Study.period"):
        assert s.controller_dt == 0.002
    with pytest.warns(DeprecationWarning):
        assert default_study(controller_dt=0.004).period == 0.004
    with pytest.raises(ParameterError, match="not both"):
        study_from_dict({"period": 0.01, "controller_dt": 0.02})
    with pytest.raises(ParameterError, match="period must be > 0"):
        study_from_dict({"period": 0.0})
    assert Study().x0[2] == 10.0 and not any(Study().x0[i] for i in (0, 1, *range(3, 12)))
