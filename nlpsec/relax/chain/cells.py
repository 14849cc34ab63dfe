"""The chain relaxation's cells: boxes of each slot's reachable set, in a frame per slot.

Frames along the motion: a move between two cells of size h can be longer than
v_max dt by about h, and the bound pays that slack in every move of a path that must
turn. Only the extent along the move costs to first order; across it a cell of width w
adds w^2 / D (plus w times the sine of half the turn). So each slot's cells are boxes in
a frame rotated to a design's motion at that slot (:class:`Frames`), and a cell is split
across the axis that adds more slack. Any frames give a valid bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...model import LN2
from ..slots import Slots

__all__ = ["Frames", "INITIAL_SPLITS", "initial_cells", "shrink_to_set"]

#: Initial cells per slot: a grid of this many per side over S_n's bounding box.
INITIAL_SPLITS = 8


@dataclass(frozen=True)
class Frames:
    """Each slot's frame (rotation by θ_n), and the relaxation in those frames.

    ``cos``, ``sin``: (N,) arrays of θ_n; ``turn``: sin of half the turn of the frames'
    trajectory at each slot (1 where unknown); ``rotated``: False for the identity;
    ``centres``: the discs' centres in each slot's frame, [(cu (N,), cv (N,)), ...];
    ``local``: the relaxation with each slot's positions in its frame
    (:meth:`nlpsec.relax.slots.Slots.in_frames`); ``margin`` [bits/channel use]: added
    to every cell value for the rounding of the rotation (:meth:`of`)."""

    cos: np.ndarray
    sin: np.ndarray
    turn: np.ndarray
    rotated: bool
    centres: list
    local: Slots
    margin: float

    @classmethod
    def of(cls, s: Slots, along=None) -> "Frames":
        """Each slot's first axis along the motion of the trajectory ``along`` ((N, 2) [m])
        at that slot (central difference), so that cells can be thin along the motion and
        long across it; the identity without ``along``."""
        N = s.N
        theta = np.zeros(N)
        turn = np.ones(N)            # sin of half the turn at each slot (1: unknown)
        if along is not None:
            q = np.asarray(along, dtype=float).reshape(N, 2)
            d = np.zeros((N, 2))
            if N > 1:
                d[1:-1] = q[2:] - q[:-2]
                d[0], d[-1] = q[1] - q[0], q[-1] - q[-2]
            ok = np.hypot(d[:, 0], d[:, 1]) > 1e-9 * max(s.step_relaxed, 1e-300)
            theta[ok] = np.arctan2(d[ok, 1], d[ok, 0])
            for n in range(1, N):   # a hover keeps the last direction
                if not ok[n]:
                    theta[n] = theta[n - 1]
            m = np.diff(q, axis=0)
            a = np.arctan2(m[:, 1], m[:, 0])
            moving = np.hypot(m[:, 0], m[:, 1]) > 1e-6 * s.step_relaxed
            half = np.abs(np.angle(np.exp(1j * (a[1:] - a[:-1])))) / 2
            turn[1:-1] = np.where(moving[1:] & moving[:-1], np.sin(half), 1.0)
        rotated = along is not None and bool(np.any(theta != 0))
        cos, sin = (np.cos(theta), np.sin(theta)) if rotated else (np.ones(N), np.zeros(N))
        centres = [_to_local(cos, sin, c) for c, _ in s.discs]
        local = s.in_frames(cos, sin) if rotated else s
        # rotating Bob, Eve and the discs' centres into the frames rounds them by a few
        # ulps of the coordinates; where those are huge against the altitude (1e5 m at
        # H = 0.01 m) that moves the rate by more than the bounds' margins. Each cell
        # value gets the rate's Lipschitz constant in q times that rounding, generously:
        # |dR/du| <= (1/ln 2 + 0.3 c_b) / u (γ sqrtV'(γ) <= 0.22), |grad u| <= 2 sqrt(u),
        # u >= H^2, and the same for Eve with w
        margin = 0.0
        if rotated:
            size = 1.0 + max(float(np.max(np.abs(np.r_[c, s.bob, s.eve]))) + float(np.max(r))
                             for c, r in s.discs)
            lipschitz = 2.0 * (2.0 / LN2 + 0.3 * (s.c_b + s.c_e)) / math.sqrt(s.h2)
            margin = lipschitz * 64.0 * np.finfo(float).eps * size
        return cls(cos=cos, sin=sin, turn=turn, rotated=rotated, centres=centres, local=local, margin=margin)

    def to_global(self, slot, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Points (u, v) of slots ``slot``'s frames in x, y [m]."""
        c, sn = self.cos[slot], self.sin[slot]
        return c * u - sn * v, sn * u + c * v

    def local_box(self, s: Slots) -> tuple[np.ndarray, ...]:
        """(u_lo, u_hi, v_lo, v_hi) per slot: the bounding box of S_n in its frame."""
        r = [rr for _, rr in s.discs]
        return (np.max([cu - rr for (cu, _), rr in zip(self.centres, r)], axis=0),
                np.min([cu + rr for (cu, _), rr in zip(self.centres, r)], axis=0),
                np.max([cv - rr for (_, cv), rr in zip(self.centres, r)], axis=0),
                np.min([cv + rr for (_, cv), rr in zip(self.centres, r)], axis=0))

    def pair(self, n: int, m: int):
        """(cos, sin) of slots n and m (the boxes' frames), or None when both are the identity."""
        if not self.rotated:
            return None
        return (self.cos[n], self.sin[n]), (self.cos[m], self.sin[m])


def _to_local(cos, sin, point) -> tuple[np.ndarray, np.ndarray]:
    x, y = float(point[0]), float(point[1])
    return cos * x + sin * y, -sin * x + cos * y


def initial_cells(s: Slots, frames: Frames) -> tuple[np.ndarray, np.ndarray]:
    """(slot (M,), cells (M, 4)): an INITIAL_SPLITS x INITIAL_SPLITS grid over each slot's
    bounding box in its frame (one cell for the first and last slots, points), rows
    u0, u1, v0, v1 [m], each shrunk to the set (:func:`shrink_to_set`)."""
    N = s.N
    x_lo, x_hi, y_lo, y_hi = frames.local_box(s)
    cells, slots = [], []
    t = np.linspace(0.0, 1.0, INITIAL_SPLITS + 1)
    for n in range(N):
        k = 1 if n in (0, N - 1) else INITIAL_SPLITS
        tx = x_lo[n] + t[:: INITIAL_SPLITS // k] * (x_hi[n] - x_lo[n])
        ty = y_lo[n] + t[:: INITIAL_SPLITS // k] * (y_hi[n] - y_lo[n])
        for i in range(k):
            for j in range(k):
                cells.append((tx[i], tx[i + 1], ty[j], ty[j + 1]))
                slots.append(n)
    slot = np.asarray(slots, dtype=int)
    return slot, shrink_to_set(s, slot, np.asarray(cells, dtype=float), centres=frames.centres)


def shrink_to_set(s: Slots, slot: np.ndarray, cells: np.ndarray, sweeps: int = 2,
                   centres=None) -> np.ndarray:
    """Each cell (rows x0, x1, y0, y1 [m]) shrunk to a box that still contains its part
    of S_n (slot n = ``slot``): within the rows y0..y1 a disc of centre c and radius r
    spans |x - c_x| <= sqrt(r² - dy²), dy the rows' distance to c_y, and the same with x
    and y swapped, for both discs, ``sweeps`` times. Only points outside S_n are cut, so
    every feasible point stays in its cell, and the compatibility test (distance between
    boxes) no longer counts the part of a boundary cell that lies outside the set, which
    is where the tips of the sets, the turn, are. A cell whose part is empty comes back
    degenerate (zero width), and the branch and bound of its value certifies it empty.
    ``centres``: the discs' centres per slot in the cells' frames, [(cu (N,), cv (N,)), ...]
    (default: the discs' own, the identity frame).
    """
    x0, x1, y0, y1 = (cells[:, k].copy() for k in range(4))
    if centres is None:
        centres = [(np.full(s.N, c[0]), np.full(s.N, c[1])) for c, _ in s.discs]
    for _ in range(sweeps):
        for (cu, cv), (_, r) in zip(centres, s.discs):
            c = (cu[slot], cv[slot])
            # outward, also by the rounding of coordinates of 1e5 m: the cut never takes a set point
            rr = r[slot] * (1 + 1e-9) + 1e-9 + 1e-12 * (np.abs(c[0]) + np.abs(c[1]) + r[slot])
            for lo_a, hi_a, lo_b, hi_b, ca, cb in ((x0, x1, y0, y1, c[0], c[1]), (y0, y1, x0, x1, c[1], c[0])):
                db = np.maximum(np.maximum(lo_b - cb, cb - hi_b), 0.0)
                half = np.sqrt(np.maximum(rr * rr - db * db, 0.0)) * (1 + 1e-9) + 1e-9
                new_lo, new_hi = np.maximum(lo_a, ca - half), np.minimum(hi_a, ca + half)
                empty = (db > rr) | (new_lo > new_hi)
                lo_a[:], hi_a[:] = np.where(empty, lo_a, new_lo), np.where(empty, lo_a, new_hi)
    return np.column_stack([x0, x1, y0, y1])
