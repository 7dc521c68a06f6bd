"""Tests of symquad.params: validation, layouts, the eq. (11)/(15) constructors, TOML I/O."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from symquad import presets
from symquad.errors import ParameterError
from symquad.params import (
    PARAM_LABELS,
    QuadParams,
    RotorLayout,
    drag_torque_constant,
    load_params,
    params_from_toml,
    params_to_toml,
    plus_layout,
    save_params,
    thrust_constant,
    x_layout,
)

GOOD = dict(mass=0.5, Ixx=5e-3, Iyy=5e-3, Izz=1e-2, k=3e-6, b=1e-7, w_max=1000.0, kd=0.25,
            gravity=9.81, kv_over_kt=1.0)


def make(**changes):
    kw = dict(GOOD, layout=plus_layout(0.25))
    kw.update(changes)
    return QuadParams(**kw)


def test_good_parameters_and_derived_quantities():
    p = make()
    assert p.hover_speed == pytest.approx(math.sqrt(0.5 * 9.81 / (4 * 3e-6)))
    assert p.hover_speed == pytest.approx(639.3, abs=0.05)
    assert p.max_thrust == pytest.approx(4 * 3e-6 * 1000.0**2)
    assert p.thrust_to_weight == pytest.approx(12.0 / 4.905)
    assert_allclose(p.inertia, np.diag([5e-3, 5e-3, 1e-2]))
    v = p.to_vector()
    assert v.shape == (len(PARAM_LABELS),)
    assert dict(zip(PARAM_LABELS, v))["r1y"] == 0.25
    assert dict(zip(PARAM_LABELS, v))["s2"] == -1.0


@pytest.mark.parametrize("field", ["mass", "Ixx", "Iyy", "Izz", "k", "b", "w_max", "gravity", "kv_over_kt"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), -float("inf")])
def test_positive_fields_reject_bad_values(field, bad):
    with pytest.raises(ParameterError, match=field):
        make(**{field: bad})


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf")])
def test_negative_or_nonfinite_drag_rejected(bad):
    with pytest.raises(ParameterError, match="kd"):
        make(kd=bad)


def test_zero_drag_allowed():
    assert make(kd=0.0).kd == 0.0


@pytest.mark.parametrize("field", ["mass", "k"])
@pytest.mark.parametrize("bad", ["0.5", None, True, [1.0]])
def test_non_numbers_rejected(field, bad):
    with pytest.raises(ParameterError, match=field):
        make(**{field: bad})


@pytest.mark.parametrize("inertia, name", [((1e-3, 1e-3, 3e-3), "Izz"), ((5e-3, 1e-3, 1e-3), "Ixx"),
                                           ((1e-3, 4e-3, 2e-3), "Iyy")])
def test_inertia_triangle_inequality(inertia, name):
    with pytest.raises(ParameterError, match=name):
        make(Ixx=inertia[0], Iyy=inertia[1], Izz=inertia[2])


def test_flat_body_on_the_triangle_boundary_is_allowed():
    # Izz = Ixx + Iyy exactly: a planar body, as the paper's numbers are.
    assert make(Ixx=2e-3, Iyy=3e-3, Izz=5e-3).Izz == 5e-3


def test_w_max_too_low_to_hover():
    hover = make().hover_speed
    with pytest.raises(ParameterError, match=r"w_max.*too low to hover"):
        make(w_max=hover)
    with pytest.raises(ParameterError, match="w_max"):
        make(w_max=0.9 * hover)
    assert make(w_max=1.01 * hover).w_max == pytest.approx(1.01 * hover)


def test_layout_errors():
    arms = [(0, 0.2, 0), (-0.2, 0, 0), (0, -0.2, 0), (0.2, 0, 0)]
    with pytest.raises(ParameterError, match=r"arms\[3\].*non-zero"):
        RotorLayout(arms=[arms[0], arms[1], (0, 0, 0), arms[3]], spins=(1, -1, 1, -1))
    with pytest.raises(ParameterError, match=r"arms\[1\] and layout.arms\[4\]"):
        RotorLayout(arms=[arms[0], arms[1], arms[2], arms[0]], spins=(1, -1, 1, -1))
    with pytest.raises(ParameterError, match="4 arm vectors"):
        RotorLayout(arms=arms[:3], spins=(1, -1, 1, -1))
    with pytest.raises(ParameterError, match=r"spins\[2\]"):
        RotorLayout(arms=arms, spins=(1, 0, 1, -1))
    with pytest.raises(ParameterError, match=r"arms\[2\].*finite"):
        RotorLayout(arms=[arms[0], (float("nan"), 0, 0), arms[2], arms[3]], spins=(1, -1, 1, -1))
    with pytest.raises(ParameterError, match="layout"):
        make(layout="plus")
    with pytest.raises(ParameterError, match="arm_length"):
        plus_layout(-1.0)
    with pytest.raises(ParameterError, match="arm_length"):
        x_layout(float("nan"))


def test_plus_layout_numbering_of_eq_18():
    arms = np.array(plus_layout(0.3).arms)
    assert_allclose(arms, [[0, 0.3, 0], [-0.3, 0, 0], [0, -0.3, 0], [0.3, 0, 0]])
    assert plus_layout(0.3).spins == (1, -1, 1, -1)


def test_x_layout_is_plus_turned_45_degrees():
    L = 0.2
    arms = np.array(x_layout(L).arms)
    assert_allclose(np.linalg.norm(arms, axis=1), L)
    angles = np.degrees(np.arctan2(arms[:, 1], arms[:, 0]))
    assert_allclose(angles, [135.0, -135.0, -45.0, 45.0])


def test_thrust_constant_eq_11():
    # Independent: T = P / V_h with P = (kv/kt) tau w, tau = k_tau T and V_h = sqrt(T / (2 rho A)).
    kv, k_tau, kt, rho, area = 0.01, 0.02, 0.012, 1.2, 0.03
    k = thrust_constant(kv, k_tau, kt, rho, area)
    w = 500.0
    T = k * w**2
    power = kv / kt * (k_tau * T) * w
    assert power == pytest.approx(T * math.sqrt(T / (2 * rho * area)), rel=1e-12)
    with pytest.raises(ParameterError, match="rho"):
        thrust_constant(kv, k_tau, kt, -1.0, area)


def test_drag_torque_constant_eq_15():
    radius, rho, cd, area = 0.1, 1.225, 1.1, 0.0314
    b = drag_torque_constant(radius, rho, cd, area)
    w = 700.0
    tau = radius * 0.5 * rho * cd * area * (w * radius) ** 2  # R * F_d with v = w R
    assert b * w**2 == pytest.approx(tau, rel=1e-12)
    with pytest.raises(ParameterError, match="cd"):
        drag_torque_constant(radius, rho, 0.0, area)


@pytest.mark.parametrize("name", presets.names())
def test_toml_round_trip(name, tmp_path):
    p = presets.get(name)
    assert params_from_toml(params_to_toml(p)) == p
    path = save_params(p, tmp_path / f"{name}.toml")
    assert load_params(path) == p


def test_toml_shorthand_layout_and_defaults():
    text = "\n".join(f"{k} = {v!r}" for k, v in GOOD.items() if k not in ("gravity", "kd", "kv_over_kt"))
    p = params_from_toml(text + '\n[layout]\ntype = "x"\narm_length = 0.25\n')
    assert p.layout == x_layout(0.25)
    assert p.gravity == 9.81 and p.kd == 0.0


def _toml_without(key):
    text = params_to_toml(presets.gibiansky())
    return "\n".join(line for line in text.splitlines() if not line.startswith(f"{key} ="))


@pytest.mark.parametrize("key", ["mass", "Ixx", "k", "w_max"])
def test_toml_missing_key_named(key):
    with pytest.raises(ParameterError, match=f"missing.*{key}"):
        params_from_toml(_toml_without(key))


def test_toml_unknown_key_named():
    with pytest.raises(ParameterError, match="massive"):
        params_from_toml("massive = 1.0\n" + params_to_toml(presets.gibiansky()))
    with pytest.raises(ParameterError, match="colour"):
        params_from_toml(params_to_toml(presets.gibiansky()) + 'colour = "red"\n')


def test_toml_bad_syntax_and_bad_file(tmp_path):
    with pytest.raises(ParameterError, match="not valid TOML"):
        params_from_toml("mass = = 1")
    with pytest.raises(ParameterError, match="cannot be read"):
        load_params(tmp_path / "missing.toml")


def test_toml_is_never_executed(tmp_path):
    marker = tmp_path / "pwned"
    text = f'__import__("pathlib").Path({str(marker)!r}).touch()\n'
    with pytest.raises(ParameterError):
        params_from_toml(text)
    assert not marker.exists()


def test_replace_validates_again():
    p = presets.gibiansky()
    assert p.replace(mass=0.6).mass == 0.6
    with pytest.raises(ParameterError, match="mass"):
        p.replace(mass=-1)
    with pytest.raises(ParameterError, match="colour"):
        p.replace(colour=1)


floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10),
                   st.sampled_from([0.0, -0.0, 1e-300, 1e300, 1e308]))


@settings(max_examples=300, deadline=None)
@given(mass=floats, Ixx=floats, Iyy=floats, Izz=floats, k=floats, b=floats, w_max=floats, kd=floats,
       gravity=floats, arm=floats)
def test_arbitrary_floats_give_valid_object_or_parameter_error(mass, Ixx, Iyy, Izz, k, b, w_max, kd, gravity, arm):
    try:
        p = QuadParams(mass=mass, Ixx=Ixx, Iyy=Iyy, Izz=Izz, k=k, b=b, w_max=w_max, kd=kd, gravity=gravity,
                       layout=plus_layout(arm))
    except ParameterError:
        return
    v = p.to_vector()
    assert np.all(np.isfinite(v))
    assert p.mass > 0 and p.k > 0 and p.kd >= 0
    assert 4 * p.k * p.w_max * p.w_max > p.mass * p.gravity
    assert math.isfinite(p.thrust_to_weight)
    assert math.isfinite(p.hover_speed)
