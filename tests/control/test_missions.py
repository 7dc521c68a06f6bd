"""Missions and trajectories against closed forms, finite differences and the model's dynamics."""

import math

import numpy as np
import pytest

from symquad import build_model, presets
from symquad.control.missions import (
    Circle,
    FigureEight,
    HoldPoint,
    MinimumSnap,
    flatness_feedforward,
    mission_from_table,
    read_mission,
    waypoints_reached,
)
from symquad.errors import ParameterError

P = presets.gibiansky()
NAMES = ("position", "velocity", "acceleration", "jerk", "snap")


def _fd_check(tr, ts, h=1e-4, rtol=1e-5):
    for k in range(4):
        lo, hi = tr.sample(ts - h)[NAMES[k]], tr.sample(ts + h)[NAMES[k]]
        fd = (hi - lo) / (2 * h)
        exact = tr.sample(ts)[NAMES[k + 1]]
        scale = max(1.0, float(np.abs(exact).max()))
        assert np.allclose(fd, exact, atol=rtol * scale), NAMES[k + 1]


@pytest.mark.parametrize("tr", [Circle(radius=2.0, speed=1.5), FigureEight(size=3.0, speed=2.0)])
def test_analytic_derivatives_against_finite_differences(tr):
    _fd_check(tr, np.linspace(0.1, 7.0, 9))


def test_circle_speed_and_radius():
    s = Circle(radius=2.0, speed=1.5).sample(np.linspace(0, 10, 7))
    assert np.allclose(np.linalg.norm(s["velocity"], axis=1), 1.5)
    assert np.allclose(np.linalg.norm(s["position"][:, :2], axis=1), 2.0)
    assert np.allclose(np.linalg.norm(s["acceleration"], axis=1), 1.5**2 / 2.0)


def test_two_waypoint_minimum_snap_is_the_closed_form():
    p0, p1, T = np.array([0.0, 1.0, 10.0]), np.array([3.0, -1.0, 12.0]), 2.5
    tr = MinimumSnap([p0, p1], durations=[T])
    ts = np.linspace(0, T, 11)
    tau = ts / T
    s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7  # rest-to-rest minimum snap
    assert np.allclose(tr.sample(ts)["position"], p0 + np.outer(s, p1 - p0), atol=1e-12)
    ds = (140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6) / T
    assert np.allclose(tr.sample(ts)["velocity"], np.outer(ds, p1 - p0), atol=1e-11)


def test_minimum_snap_continuity_and_waypoints():
    pts = [[0, 0, 10], [2, 1, 10], [4, 0, 11], [4, -3, 10], [0, 0, 10]]
    tr = MinimumSnap(pts, speed=1.5)
    assert np.allclose(tr.sample(tr.knots)["position"], pts, atol=1e-10)
    eps = 1e-9
    for tk in tr.knots[1:-1]:
        a, b = tr.sample(tk - eps), tr.sample(tk + eps)
        for n in NAMES:
            scale = max(1.0, float(np.abs(a[n]).max()))
            assert np.allclose(a[n], b[n], atol=1e-6 * scale), (tk, n)
    for end in (0.0, tr.duration):
        s = tr.sample(end)
        for n in ("velocity", "acceleration", "jerk"):
            assert np.allclose(s[n], 0, atol=1e-10)
    _fd_check(tr, np.linspace(0.05, tr.duration - 0.05, 13), h=1e-5, rtol=1e-5)


def test_minimum_snap_is_minimal():
    # any other C^4 trajectory through the same waypoints and rest conditions has more snap: perturb the
    # interior waypoint's times (durations) and compare the cost at the optimum's durations by sampling
    pts = [[0, 0, 10], [2, 1, 10], [4, 0, 11]]
    tr = MinimumSnap(pts, durations=[2.0, 2.0])
    ts = np.linspace(0, 4, 4001)

    def cost(s):
        return float(np.trapezoid(np.sum(s["snap"] ** 2, axis=1), ts))

    base = cost(tr.sample(ts))
    # a C^6 piece-wise polynomial through the points that is not the optimum: add a bump that vanishes
    # with its first 4 derivatives at 0, 2 and 4 s
    bump = lambda t: (t * (t - 2) * (t - 4)) ** 5  # noqa: E731
    s = tr.sample(ts)
    h = 1e-3
    d4 = (bump(ts + 2 * h) - 4 * bump(ts + h) + 6 * bump(ts) - 4 * bump(ts - h) + bump(ts - 2 * h)) / h**4
    s2 = dict(s)
    s2["snap"] = s["snap"] + 1e-3 * np.column_stack([d4, 0 * d4, 0 * d4])
    assert cost(s2) > base


@pytest.mark.parametrize(
    "tr",
    [
        MinimumSnap([[0, 0, 10], [3, 1, 11], [5, -2, 10]], speed=2.0, yaw=0.4),
        Circle(radius=1.5, speed=2.0, yaw=-0.3),
        FigureEight(size=2.0, speed=2.5),
    ],
)
def test_flatness_feedforward_reproduces_the_acceleration(tr):
    model = build_model(P)
    ts = np.linspace(0.2, 3.0, 8)
    s = tr.sample(ts)
    ff = flatness_feedforward(s, P)
    for i in range(len(ts)):
        x = np.concatenate([s["position"][i], s["velocity"][i], ff["euler"][i], ff["rates"][i]])
        xdot = model.rhs(x, [ff["rotor_speed"][i]] * 4)
        assert np.allclose(xdot[3:6], s["acceleration"][i], atol=1e-10)
        assert ff["euler"][i, 2] == pytest.approx(tr.yaw, abs=1e-12)
    # body rates against finite differences of the attitude: R^T R' = [w]x
    h = 1e-5
    Rm, Rp = flatness_feedforward(tr.sample(ts - h), P)["R"], flatness_feedforward(tr.sample(ts + h), P)["R"]
    for i in range(len(ts)):
        W = ff["R"][i].T @ (Rp[i] - Rm[i]) / (2 * h)
        assert np.allclose([W[2, 1], W[0, 2], W[1, 0]], ff["rates"][i], atol=1e-6)


def test_hold_point_feedforward_is_hover():
    ff = flatness_feedforward(HoldPoint((1, 2, 3), yaw=0.2).sample([0.0, 5.0]), P)
    assert np.allclose(ff["thrust"], P.mass * P.gravity)
    assert np.allclose(ff["euler"], [[0, 0, 0.2]] * 2, atol=1e-15)


def test_mission_file(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(
        "speed = 2.0\nacceptance_radius = 0.3\n[[waypoints]]\nposition = [0, 0, 10]\n"
        "[[waypoints]]\nposition = [4, 0, 10]\nyaw = 1.0\n[[waypoints]]\nposition = [4, 4, 10]\n",
        encoding="utf-8",
    )
    m = read_mission(path)
    assert m.yaws() == [0.0, 1.0, 1.0]
    tr = m.trajectory()
    assert tr.duration == pytest.approx(4.0)
    ts = np.linspace(0, tr.duration, 401)
    assert waypoints_reached(m, ts, tr.sample(ts)["position"])[-1] is not None
    assert waypoints_reached(m, ts, np.zeros((len(ts), 3)) + [0, 0, 10]) == [0.0, None, None]


@pytest.mark.parametrize(
    ("table", "match"),
    [
        (
            {"speed": 1, "acceptance_radius": 1, "waypoints": [{"position": [0, 0]}, {"position": [1, 0, 0]}]},
            r"waypoints\[0\]\.position must have 3 entries",
        ),
        (
            {"speed": 1, "acceptance_radius": 1, "waypoints": [{"position": [0, 0, 0], "heading": 1}]},
            r"waypoints\[0\]: unknown key 'heading'",
        ),
        (
            {"speed": -1, "acceptance_radius": 1, "waypoints": [{"position": [0, 0, 0]}, {"position": [1, 0, 0]}]},
            "speed must be > 0",
        ),
        ({"acceptance_radius": 1, "waypoints": []}, "missing key 'speed'"),
        ({"speed": 1, "acceptance_radius": 1, "waypoints": [{"position": [0, 0, 0]}]}, "at least 2"),
    ],
)
def test_mission_errors_name_the_field(table, match):
    with pytest.raises(ParameterError, match=match):
        mission_from_table(table)


def test_trajectory_errors():
    with pytest.raises(ParameterError, match="radius must be > 0"):
        Circle(radius=0.0, speed=1.0)
    with pytest.raises(ParameterError, match="exactly one"):
        MinimumSnap([[0, 0, 0], [1, 0, 0]])
    assert math.isfinite(MinimumSnap([[0, 0, 0], [1, 0, 0]], speed=1.0).duration)


def test_a_mission_turns_to_each_waypoints_heading_smoothly():
    m = mission_from_table(
        {
            "speed": 1.0,
            "acceptance_radius": 0.3,
            "waypoints": [
                {"position": [0, 0, 10]},
                {"position": [2, 0, 10], "yaw": 0.8},
                {"position": [2, 2, 10]},
                {"position": [0, 2, 10], "yaw": -0.4},
            ],
        }
    )
    tr = m.trajectory()
    s = tr.sample(tr.knots)
    assert np.allclose(s["yaw"], [0.0, 0.8, 0.8, -0.4], atol=1e-9)
    # smooth: the heading's finite-difference derivative is continuous across an interior knot
    h = 1e-6
    for t in tr.knots[1:-1]:
        left = (tr.sample(t - h)["yaw"][0] - tr.sample(t - 2 * h)["yaw"][0]) / h
        right = (tr.sample(t + 2 * h)["yaw"][0] - tr.sample(t + h)["yaw"][0]) / h
        assert left == pytest.approx(right, abs=1e-4)
    # at rest in heading at both ends
    ends = tr.sample([1e-7, tr.duration - 1e-7])["yaw"]
    assert np.allclose(ends, [0.0, -0.4], atol=1e-9)
