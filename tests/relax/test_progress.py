"""When a refinement stops for want of progress (nlpsec.relax.progress)."""

import math

from nlpsec.relax.progress import stalled


def test_stall_rule():
    # too few rounds, or already below the goal, or an infinite bound: never stalled
    assert not stalled([(1.0, 2.0), (2.0, 1.5)], goal=1.0, left=100.0)
    assert not stalled([(1.0, 2.0), (2.0, 1.5), (3.0, 0.9)], goal=1.0, left=100.0)
    assert not stalled([(1.0, math.inf), (2.0, 1.5), (3.0, 1.4)], goal=1.0, left=100.0)
    # no progress over the last half: stalled
    assert stalled([(1.0, 2.0), (2.0, 1.5), (3.0, 1.5), (4.0, 1.5)], goal=1.0, left=100.0)
    # 0.1 per unit from 1.5 to 1.0 needs 5 units: stalled with 4 left, not with 6
    hist = [(1.0, 1.7), (2.0, 1.6), (3.0, 1.5)]
    assert stalled(hist, goal=1.0, left=4.0)
    assert not stalled(hist, goal=1.0, left=6.0)
