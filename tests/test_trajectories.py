import numpy as np
import pytest

from nlpsec import Scenario, check_feasible
from nlpsec import trajectories


def feasible(s, q):
    return check_feasible(s, q, np.zeros(s.N)).ok


@pytest.mark.parametrize("T", [21.0, 30.0, 42.0, 60.0, 80.0])
def test_line_segment_is_feasible(T):
    s = Scenario.paper(T=T)
    q = trajectories.line_segment(s)
    assert feasible(s, q)


def test_line_segment_hovers_above_bob_when_time_allows():
    s = Scenario.paper(T=60.0)
    q = trajectories.line_segment(s)
    at_bob = np.linalg.norm(q - np.asarray(s.bob), axis=1) < 1e-9
    # 223.6 m each way at 10 m/s: about 59 - 2*22.4 slots of hovering
    assert at_bob.sum() >= 13


def test_turning_point_when_bob_is_out_of_reach():
    s = Scenario.paper(T=42.0)
    h = trajectories.turning_point(s, s.bob)
    D = (s.N - 1) * s.step
    used = np.linalg.norm(h - s.q_start) + np.linalg.norm(np.asarray(s.q_end) - h)
    assert used == pytest.approx(D, rel=1e-9)
    assert np.linalg.norm(h - s.bob) > 1.0
    # h lies on the segment q_start -> Bob
    u = (np.asarray(s.bob) - s.q_start) / np.linalg.norm(np.asarray(s.bob) - s.q_start)
    v = (h - s.q_start) / np.linalg.norm(h - s.q_start)
    assert v @ u == pytest.approx(1.0)


@pytest.mark.parametrize("seed", range(20))
def test_random_trajectories_are_feasible(seed):
    rng = np.random.default_rng(seed)
    s = Scenario.paper(T=float(rng.choice([21.0, 25.0, 42.0, 60.0])))
    assert feasible(s, trajectories.random_smooth(s, rng, n_waypoints=int(rng.integers(1, 4))))
    assert feasible(s, trajectories.fly_hover_fly(s, trajectories.hover_point_sample(s, rng)))
