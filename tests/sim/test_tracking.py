"""symquad.sim.metrics.tracking_metrics against hand computations on made-up flights."""

import json
import math

import numpy as np
import pytest

from symquad.control.missions import mission_from_table
from symquad.errors import ParameterError
from symquad.sim.metrics import tracking_metrics
from symquad.sim.results import SimResult

MISSION = mission_from_table(
    {
        "speed": 1.0,
        "acceptance_radius": 0.5,
        "waypoints": [{"position": [0, 0, 0]}, {"position": [4, 0, 0]}, {"position": [4, 3, 0]}],
    }
)


def _result(pos, ref, dt=0.5):
    pos, ref = np.asarray(pos, dtype=float), np.asarray(ref, dtype=float)
    t = dt * np.arange(len(pos))
    sig = {n: pos[:, i] for i, n in enumerate("xyz")}
    sig.update({f"{n}_ref": ref[:, i] for i, n in enumerate("xyz")})
    return SimResult(t, sig, dict.fromkeys(sig, "m"))


def test_rms_and_max_of_the_3d_distance():
    # distances 0, 5 (a 3-4-0 triangle), 13 (5-12-0 offset in y, z), 1
    pos = [[0, 0, 0], [3, 4, 0], [1, 5, 12], [2, 2, 3]]
    ref = [[0, 0, 0], [0, 0, 0], [1, 0, 0], [2, 2, 2]]
    m = tracking_metrics(_result(pos, ref))
    assert m["max_position_error"] == 13.0
    assert m["rms_position_error"] == pytest.approx(math.sqrt((0 + 25 + 169 + 1) / 4), rel=1e-15)
    assert m["waypoints"] == []
    json.dumps(m)


def test_waypoints_reached_in_order_within_the_radius():
    # goes past the second waypoint's spot before the first is reached: it counts only afterwards
    pos = [[4, 0.2, 0], [0.3, 0, 0], [2, 0, 0], [3.8, 0.1, 0], [4, 1, 0], [4.1, 2.7, 0]]
    m = tracking_metrics(_result(pos, pos), MISSION)
    assert m["rms_position_error"] == 0.0 and m["max_position_error"] == 0.0
    assert m["waypoints"] == [
        {"position": [0.0, 0.0, 0.0], "reached_at": 0.5},
        {"position": [4.0, 0.0, 0.0], "reached_at": 1.5},
        {"position": [4.0, 3.0, 0.0], "reached_at": 2.5},
    ]


def test_a_missed_waypoint_is_null_and_does_not_hide_the_later_ones():
    pos = [[0, 0, 0], [2, 0, 0], [3.4, 0, 0], [4, 3, 0]]  # never within 0.5 m of (4, 0, 0)
    m = tracking_metrics(_result(pos, pos), MISSION)
    assert [w["reached_at"] for w in m["waypoints"]] == [0.0, None, 1.5]
    assert json.loads(json.dumps(m))["waypoints"][1]["reached_at"] is None


def test_an_empty_result_and_bad_arguments():
    empty = _result(np.zeros((0, 3)), np.zeros((0, 3)))
    m = tracking_metrics(empty, MISSION)
    assert math.isnan(m["rms_position_error"]) and math.isnan(m["max_position_error"])
    assert [w["reached_at"] for w in m["waypoints"]] == [None] * 3
    no_ref = SimResult(np.zeros(1), {"x": np.zeros(1), "y": np.zeros(1), "z": np.zeros(1)}, dict.fromkeys("xyz", "m"))
    with pytest.raises(ParameterError, match="x_ref"):
        tracking_metrics(no_ref)
    with pytest.raises(ParameterError, match="result"):
        tracking_metrics({"x": [0]})
    with pytest.raises(ParameterError, match="mission"):
        tracking_metrics(_result([[0, 0, 0]], [[0, 0, 0]]), mission=[[0, 0, 0]])
