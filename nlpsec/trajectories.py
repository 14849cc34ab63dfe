"""Feasible reference trajectories: the fixed pieces shared by every backend.

All functions return an ``(N, 2)`` array of horizontal positions [m] with
``q[0] = q_start``, ``q[N-1] = q_end`` and every move at most ``v_max * dt``
(constraint (1)), built by walking along a polyline at arc lengths ``s_n`` whose
increments are at most ``v_max * dt``.
"""

from __future__ import annotations

import math

import numpy as np

from .scenario import Scenario

__all__ = ["along_polyline", "fly_hover_fly", "line_segment", "turning_point", "random_smooth"]


def along_polyline(waypoints, s) -> np.ndarray:
    """Points at arc lengths ``s`` [m] along the polyline through ``waypoints``."""
    w = np.asarray(waypoints, dtype=float)
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.clip(np.asarray(s, dtype=float), 0.0, cum[-1])
    return np.column_stack([np.interp(s, cum, w[:, 0]), np.interp(s, cum, w[:, 1])])


def turning_point(scenario: Scenario, target) -> np.ndarray:
    """The point on the segment q_start -> ``target`` farthest from q_start from which
    q_end is still reachable in the flight period; ``target`` itself when it is reachable.

    With u the unit direction, a = q_start - q_end and D = (N-1) v_max dt, the point
    q_start + t u is reachable while t + |a + t u| <= D, i.e.
    t <= (D^2 - |a|^2) / (2 (a.u + D)).
    """
    qs, qe = np.asarray(scenario.q_start), np.asarray(scenario.q_end)
    target = np.asarray(target, dtype=float)
    length = float(np.linalg.norm(target - qs))
    if length == 0.0:
        return qs.copy()
    u = (target - qs) / length
    a = qs - qe
    D = (scenario.N - 1) * scenario.step
    den = 2.0 * (float(a @ u) + D)
    t_max = (D * D - float(a @ a)) / den if den > 0 else 0.0
    t = min(length, max(0.0, t_max) * (1.0 - 1e-12))
    return qs + t * u


def fly_hover_fly(scenario: Scenario, hover) -> np.ndarray:
    """Fly at v_max from q_start toward ``hover``, hover there, fly at v_max to q_end.

    When ``hover`` cannot be reached and left in time, the UAV turns at
    :func:`turning_point` instead (and does not hover).
    """
    qs, qe = np.asarray(scenario.q_start), np.asarray(scenario.q_end)
    h = turning_point(scenario, hover)
    l1 = float(np.linalg.norm(h - qs))
    total = l1 + float(np.linalg.norm(qe - h))
    n = np.arange(scenario.N)
    step = scenario.step
    s = np.maximum(np.minimum(n * step, l1), total - (scenario.N - 1 - n) * step)
    q = along_polyline([qs, h, qe], s)
    q[0], q[-1] = qs, qe
    return q


def line_segment(scenario: Scenario) -> np.ndarray:
    """The line-segment trajectory of the POFT scheme: fly-hover-fly via the point above Bob.

    The straight q_start -> q_end line is not used: in the paper's geometry it is the
    perpendicular bisector of Bob and Eve, where the secrecy rate is zero.
    """
    return fly_hover_fly(scenario, scenario.bob)


def random_smooth(scenario: Scenario, rng: np.random.Generator, n_waypoints: int = 2) -> np.ndarray:
    """A random feasible trajectory through ``n_waypoints`` random waypoints, flown at
    constant speed; waypoints are pulled toward the straight start-end line until the
    path fits in the flight period."""
    qs, qe = np.asarray(scenario.q_start), np.asarray(scenario.q_end)
    D = (scenario.N - 1) * scenario.step
    centre = 0.5 * (qs + qe)
    radius = 0.5 * D
    ts = np.sort(rng.uniform(0.0, 1.0, n_waypoints))
    base = qs + ts[:, None] * (qe - qs)
    target = centre + rng.uniform(-radius, radius, size=(n_waypoints, 2))

    def path(alpha: float) -> np.ndarray:
        return np.vstack([qs, base + alpha * (target - base), qe])

    def length(w: np.ndarray) -> float:
        return float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)))

    lo, hi = 0.0, 1.0
    if length(path(hi)) > D:
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if length(path(mid)) <= D else (lo, mid)
        alpha = lo
    else:
        alpha = hi
    w = path(alpha)
    total = min(length(w), D)
    s = np.linspace(0.0, total, scenario.N)
    q = along_polyline(w, s)
    q[0], q[-1] = qs, qe
    return q


def hover_point_sample(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    """A random hover point near Bob (within 1.5 times the Bob-Eve distance)."""
    bob, eve = np.asarray(scenario.bob), np.asarray(scenario.eve)
    scale = max(float(np.linalg.norm(eve - bob)), scenario.H)
    r = scale * 0.75 * math.sqrt(rng.uniform())
    phi = rng.uniform(0.0, 2.0 * math.pi)
    return bob + r * np.array([math.cos(phi), math.sin(phi)])
