"""The rows OSQP gets: one per distinct sample, constant rows checked outside OSQP.

The first sample of a segment is the last of the one before (same time, shared
node derivatives), and a row with no free unknown (a fully pinned segment) is a
constant; neither goes to OSQP. These tests check that the limits still hold on
every sample and that a constant row beyond its bound is still infeasible.
"""

from __future__ import annotations

import numpy as np
import pytest

from offboard.planner import plan
from offboard.planner.spec import InfeasibleError

REST = {"velocity": [0.0, 0.0, 0.0], "acceleration": [0.0, 0.0, 0.0], "jerk": [0.0, 0.0, 0.0]}


def four_waypoints(vmax_x: float) -> dict:
    """Segment 0 fully pinned (rest -> 0.2 m/s at waypoint 1: it overshoots in between),
    segments 1 and 2 free at waypoint 2."""
    return {
        "waypoints": [
            {"t": 0.0, "position": [0.0, 0.0, 1.0], **REST},
            {"t": 2.0, "position": [1.0, 0.0, 1.0], "velocity": [0.2, 0.0, 0.0], "acceleration": [0.0, 0.0, 0.0], "jerk": [0.0, 0.0, 0.0]},
            {"t": 3.5, "position": [2.0, 0.0, 1.0]},
            {"t": 5.0, "position": [3.0, 0.0, 1.0], **REST},
        ],
        "order": 7,
        "limits": {"velocity_m_s": [vmax_x, 5.0, 5.0]},
    }


def sample_times(traj, samples: int = 12) -> np.ndarray:
    taus = np.linspace(0.0, 1.0, samples)
    return np.concatenate([traj.times_s[i] + taus * traj.durations_s[i] for i in range(traj.n_segments)])


def pinned_segment_peak() -> float:
    """Largest sampled |v_x| of segment 0, fixed by its pins (the closed form's segment 0)."""
    # (12 samples on [0, 2] s: the OSQP method's samples of segment 0)
    free = plan({k: v for k, v in four_waypoints(5.0).items() if k != "limits"}, "euler-lagrange")
    t = np.linspace(0.0, 1.0, 12) * 2.0
    return float(np.abs(free.position_derivative(t, 1)[:, 0]).max())


def test_a_pinned_segment_beyond_the_bound_is_infeasible():
    """GIVEN a fully pinned segment whose sampled |v_x| peaks above the bound (1 m in 2 s
    between pinned 0 and 0.2 m/s: it overshoots 0.5 m/s), segments 1 and 2 free
    WHEN planned by OSQP with the bound just under that peak
    THEN InfeasibleError (the constant rows are checked even though OSQP does not see them).
    """
    peak = pinned_segment_peak()
    assert peak > 0.5
    with pytest.raises(InfeasibleError):
        plan(four_waypoints(peak - 1e-3), "osqp")


def test_limits_hold_on_every_sample_including_shared_and_pinned_ones():
    """GIVEN the same problem with the bound just above the pinned segment's peak (active on
    segments 1 and 2, whose unconstrained |v_x| goes higher)
    WHEN planned by OSQP
    THEN every sample of both segments (the shared junction sample included) meets the bound.
    """
    peak = pinned_segment_peak()
    bound = peak + 1e-3
    free = plan({k: v for k, v in four_waypoints(5.0).items() if k != "limits"}, "euler-lagrange")
    assert np.abs(free.position_derivative(sample_times(free), 1)[:, 0]).max() > bound + 0.05
    traj = plan(four_waypoints(bound), "osqp")
    v = traj.position_derivative(sample_times(traj), 1)[:, 0]
    assert np.max(np.abs(v)) <= bound + 1e-9
    assert np.max(np.abs(v)) >= bound - 1e-9  # active
