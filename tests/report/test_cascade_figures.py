"""The cascade's figures read back what they drew: the flight's own signals, its waypoints, its error."""

import numpy as np
import pytest

from symquad import build_model
from symquad.control.cascade import cascade_controller
from symquad.control.missions import mission_from_table
from symquad.control.pid import pid_controller
from symquad.errors import ParameterError
from symquad.report.cascade_figures import path_figure, position_error, tracking_error_figure
from symquad.sim.runner import simulate

# Three waypoints, 1.5 s: the flight reaches the second (within 0.6 m) but not yet the third.
MISSION = mission_from_table(
    {
        "speed": 2.0,
        "acceptance_radius": 0.6,
        "waypoints": [{"position": [0, 0, 10]}, {"position": [2, 0, 10]}, {"position": [2, 2, 11]}],
    }
)


@pytest.fixture(scope="module")
def flight():
    m = build_model()
    ctl = cascade_controller(m.params, reference=MISSION.trajectory())
    return simulate(m, ctl, [0, 0, 10] + [0] * 9, 1.5, mission=MISSION, backend="casadi")


def _reached_by_hand(t, pos, mission):
    """When each waypoint was first reached after the last one reached (a second implementation, a loop)."""
    out, start = [], 0
    for w in mission.waypoints:
        k = start
        while k < len(t) and np.sqrt(np.sum((pos[k] - np.array(w.position)) ** 2)) > mission.acceptance_radius:
            k += 1
        if k == len(t):  # missed: the next one is looked for from the last reached
            out.append(None)
            continue
        out.append(float(t[k]))
        start = k
    return out


def test_path_figure_draws_the_flight_the_reference_and_the_waypoints(flight):
    ax = path_figure(flight).axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("x [m]", "y [m]", "z [m]")
    assert ax.name == "3d" and ax.get_aspect() == "equal"
    lines = {ln.get_gid(): ln for ln in ax.lines}
    for gid, names in (("flown", ("x", "y", "z")), ("reference", ("x_ref", "y_ref", "z_ref"))):
        drawn = np.column_stack(lines[gid].get_data_3d())
        np.testing.assert_array_equal(drawn, np.column_stack([flight[n] for n in names]))
    reached = _reached_by_hand(flight.time, flight.stack(["x", "y", "z"]), MISSION)
    assert reached[0] == 0.0 and reached[1] is not None and reached[2] is None  # one of each kind
    assert [w["reached_at"] for w in flight.meta["tracking"]["waypoints"]] == reached
    scatters = {c.get_gid(): np.column_stack(c._offsets3d) for c in ax.collections}
    positions = MISSION.positions()
    np.testing.assert_array_equal(scatters["reached"], positions[[r is not None for r in reached]])
    np.testing.assert_array_equal(scatters["not_reached"], positions[[r is None for r in reached]])
    labels = [t.get_text().strip() for t in ax.texts]
    assert labels == ["1: 0.0 s", f"2: {reached[1]:.1f} s", "3: not reached"]
    err = np.linalg.norm(flight.stack(["x", "y", "z"]) - flight.stack(["x_ref", "y_ref", "z_ref"]), axis=1)
    assert ax.get_title() == f"RMS position error {np.sqrt(np.mean(err**2)):.3g} m, 2 of 3 waypoints reached"


def test_path_figure_joins_the_labels_of_waypoints_at_one_position(flight):
    import copy

    other = copy.copy(flight)
    wps = [dict(w) for w in flight.meta["tracking"]["waypoints"]]
    wps.append({"position": wps[0]["position"], "reached_at": None})  # back to the start, not reached
    other.meta = {**flight.meta, "tracking": {**flight.meta["tracking"], "waypoints": wps}}
    labels = [t.get_text().strip() for t in path_figure(other).axes[0].texts]
    assert labels[0] == "1: 0.0 s, 4: not reached" and len(labels) == 3


def test_tracking_error_figure_is_the_distance_to_the_reference(flight):
    ax = tracking_error_figure(flight).axes[0]
    assert ax.get_xlabel() == "time [s]" and ax.get_ylabel() == "position error |p - p_ref| [m]"
    dx = [flight[a] - flight[f"{a}_ref"] for a in "xyz"]
    err = np.sqrt(dx[0] ** 2 + dx[1] ** 2 + dx[2] ** 2)
    lines = {}
    for ln in ax.lines:
        lines.setdefault(ln.get_gid(), []).append(ln)
    np.testing.assert_array_equal(lines["error"][0].get_xdata(), flight.time)
    np.testing.assert_allclose(lines["error"][0].get_ydata(), err, rtol=0, atol=1e-15)
    np.testing.assert_allclose(position_error(flight), err, rtol=0, atol=1e-15)
    assert lines["rms"][0].get_ydata()[0] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)
    reached = _reached_by_hand(flight.time, flight.stack(["x", "y", "z"]), MISSION)
    assert [ln.get_xdata()[0] for ln in lines["reached"]] == [t for t in reached if t is not None]
    assert [t.get_text() for t in ax.texts] == ["1", "2"]


def test_figures_refuse_what_is_not_a_cascade_flight(flight):
    m = build_model()
    pid = simulate(m, pid_controller(m.params), [0, 0, 10] + [0] * 9, 0.1, backend="casadi")
    for fig in (path_figure, tracking_error_figure):
        with pytest.raises(ParameterError, match="x_ref"):
            fig(pid)
        with pytest.raises(ParameterError, match="SimResult"):
            fig({"x": [0.0]})
    import copy

    bare = copy.copy(flight)
    bare.meta = {k: v for k, v in flight.meta.items() if k != "tracking"}
    with pytest.raises(ParameterError, match="tracking"):
        path_figure(bare)
