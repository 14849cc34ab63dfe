"""Boxes of (x, y, P) and what the branch and bounds do with them: test them against
the reachable sets, find feasible points in them, cut and bisect them.

A group is one slot problem (a slot n, or a slot n restricted to the points within a
distance rho of a "pivot" box: :mod:`nlpsec.relax.pivot`, the chain's cells); its boxes
cover S_n x [0, P_max].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels import box_bound
from .slots import REL, Slots, box_dist2, dist2_range, xy

__all__ = ["Boxes", "SPLITS_Q", "SPLITS_P", "initial_boxes", "misses_discs", "feasible_point", "bisect"]

#: Initial boxes per group: a SPLITS_Q x SPLITS_Q grid in q times SPLITS_P power intervals.
SPLITS_Q = 4
SPLITS_P = 4


@dataclass(frozen=True)
class Boxes:
    """Boxes as a struct of arrays: box i is [x0[i], x1[i]] x [y0[i], y1[i]] [m] x
    [p0[i], p1[i]] [W], and belongs to group ``group[i]``."""

    group: np.ndarray
    x0: np.ndarray
    x1: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    p0: np.ndarray
    p1: np.ndarray

    def __len__(self) -> int:
        return int(self.group.size)

    def __getitem__(self, index) -> "Boxes":
        """The boxes selected by ``index`` (a mask or indices), as new arrays."""
        return Boxes(*(a[index] for a in (self.group, *self.extent)))

    @property
    def extent(self) -> tuple[np.ndarray, ...]:
        """(x0, x1, y0, y1, p0, p1)."""
        return self.x0, self.x1, self.y0, self.y1, self.p0, self.p1


def misses_discs(s: Slots, slot, x0, x1, y0, y1, pivot=None) -> np.ndarray:
    """True where the box certainly misses S_n (farther than a radius from a centre),
    or, with ``pivot`` = (bx0, bx1, by0, by1, rho) per box, is farther than rho from the
    pivot box."""
    miss = np.zeros(np.shape(x0), dtype=bool)
    # an absolute pad for the rounding of the coordinates themselves: the end slots' discs
    # have radii of feas_tol * v_max dt (5e-7 m at dt = 0.05 s), far below 1e-11 of a
    # coordinate of 1e4 m
    big = np.maximum(np.maximum(np.abs(x0), np.abs(x1)), np.maximum(np.abs(y0), np.abs(y1)))
    for c, r in s.discs:
        c = xy(c, slot)
        d2, _ = dist2_range(x0, x1, y0, y1, c)
        pad = 1e-13 * (1.0 + big + np.abs(c[0]) + np.abs(c[1]))
        miss |= d2 * (1 - REL) > (r[slot] + pad) ** 2
    if pivot is not None:
        bx0, bx1, by0, by1, rho = pivot
        miss |= box_dist2(x0, x1, y0, y1, bx0, bx1, by0, by1) * (1 - REL) > rho**2
    return miss


def feasible_point(s: Slots, slot, x, y, pivot=None, sweeps: int = 4):
    """Move (x, y) into S_n (and the pivot set) by projecting onto each set in turn, up
    to ``sweeps`` times (alternating projections: a thin intersection, as of a pivot's
    set with a reachable set, needs more than one); mask of success. The sets are shrunk
    by the rounding margin, so an accepted point is in them."""
    x, y = np.array(x, dtype=float), np.array(y, dtype=float)
    slot = np.broadcast_to(slot, x.shape)
    ok = np.zeros(x.shape, dtype=bool)
    for _ in range(sweeps):
        todo = ~ok
        pv = None if pivot is None else tuple(np.broadcast_to(a, x.shape)[todo] for a in pivot)
        x[todo], y[todo], ok[todo] = _project_once(s, slot[todo], x[todo], y[todo], pv)
        if ok.all():
            break
    return x, y, ok


def _project_once(s: Slots, slot, x, y, pivot=None):
    """One sweep of :func:`feasible_point`: the pivot set, then each disc."""
    if pivot is not None:
        bx0, bx1, by0, by1, rho = pivot
        nx, ny = np.clip(x, bx0, bx1), np.clip(y, by0, by1)
        d = np.hypot(x - nx, y - ny)
        out = d > rho
        f = np.where(out, rho / np.where(out, d, 1.0) * (1 - 1e-12), 1.0)
        x, y = nx + (x - nx) * f, ny + (y - ny) * f
    for c, r in s.discs:
        c = xy(c, slot)
        r = r[slot] / (1 + REL)
        dx, dy = x - c[0], y - c[1]
        d = np.hypot(dx, dy)
        out = d > r
        f = np.where(out, r / np.where(out, d, 1.0) * (1 - 1e-12), 1.0)
        x, y = c[0] + dx * f, c[1] + dy * f
    ok = np.ones(np.shape(x), dtype=bool)
    for c, r in s.discs:
        c = xy(c, slot)
        ok &= (x - c[0]) ** 2 + (y - c[1]) ** 2 <= (r[slot] / (1 + REL)) ** 2
    if pivot is not None:
        bx0, bx1, by0, by1, rho = pivot
        ok &= box_dist2(x, x, y, y, bx0, bx1, by0, by1) <= (rho / (1 + REL)) ** 2
    return x, y, ok


def initial_boxes(s: Slots, g_slot, g_pivot=None, splits_q: int = SPLITS_Q, g_prange=None) -> Boxes:
    """``splits_q``^2 * SPLITS_P boxes per group g (slot ``g_slot[g]``) covering S_n's
    bounding box (intersected with the pivot set's, see :func:`misses_discs`) x [0, P_max],
    or x [p_lo[g], p_hi[g]] [W] with ``g_prange`` = (p_lo, p_hi)."""
    splits_p = SPLITS_P
    x_lo, x_hi, y_lo, y_hi = (a[g_slot] for a in s.bounding_box())
    if g_pivot is not None:
        bx0, bx1, by0, by1, rho = g_pivot
        x_lo, x_hi = np.maximum(x_lo, bx0 - rho), np.minimum(x_hi, bx1 + rho)
        y_lo, y_hi = np.maximum(y_lo, by0 - rho), np.minimum(y_hi, by1 + rho)
        # an empty intersection: keep a valid (reversed-free) box, the miss test drops it
        x_hi, y_hi = np.maximum(x_hi, x_lo), np.maximum(y_hi, y_lo)
    tq = np.linspace(0.0, 1.0, splits_q + 1)
    tp = np.linspace(0.0, 1.0, splits_p + 1)
    ix, iy, ip = (a.ravel() for a in np.meshgrid(
        np.arange(splits_q), np.arange(splits_q), np.arange(splits_p), indexing="ij"))
    grp = np.repeat(np.arange(g_slot.size), ix.size)
    ix, iy, ip = (np.tile(a, g_slot.size) for a in (ix, iy, ip))

    def cut(lo, hi, t, i, last):
        lo, hi = lo[grp], hi[grp]
        return lo + t[i] * (hi - lo), np.where(i == last, hi, lo + t[np.minimum(i + 1, last)] * (hi - lo))

    x0, x1 = cut(x_lo, x_hi, tq, ix, splits_q - 1)
    y0, y1 = cut(y_lo, y_hi, tq, iy, splits_q - 1)
    p_lo, p_hi = (np.zeros(g_slot.size), np.full(g_slot.size, s.p_max)) if g_prange is None else g_prange
    p0, p1 = cut(np.asarray(p_lo, float), np.asarray(p_hi, float), tp, ip, splits_p - 1)
    return Boxes(grp, x0, x1, y0, y1, p0, p1)


def bisect(s: Slots, lam: float, slot, boxes: Boxes, bound=box_bound, power_only: bool = False) -> Boxes:
    """Each box bisected along the variable that loosens its bound most: P when the
    bound with only P's width left exceeds the one with only q's, else q's wider axis
    (``slot``: each box's slot). Returns the children, first halves then second halves,
    each in its parent's group.

    Both bounds are the smaller of the two kinds (:func:`box_bound`): asking the
    second-order one alone splits large boxes where it is the looser one along the wrong
    variable, and such boxes then take many times the splits.

    ``bound``: the bound that decides instead (any choice keeps every bound valid). The
    chain's small cells use the first-order one, which costs about a third of the two.
    ``power_only``: every box is bisected in P (for chain cells whose extent in q the
    chain refines itself, where the bounds' looseness is in P)."""
    x0, x1, y0, y1, p0, p1 = boxes.extent
    xm, ym, pm = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (p0 + p1)
    if power_only:
        return Boxes(np.r_[boxes.group, boxes.group], np.r_[x0, x0], np.r_[x1, x1], np.r_[y0, y0], np.r_[y1, y1],
                     np.r_[p0, pm], np.r_[pm, p1])
    both = bound(s, lam, np.r_[xm, x0], np.r_[xm, x1], np.r_[ym, y0], np.r_[ym, y1],
                 np.r_[p0, pm], np.r_[p1, pm], np.r_[slot, slot])
    u_p, u_q = both[:np.size(x0)], both[np.size(x0):]
    split_p = u_p > u_q
    split_x = ~split_p & (x1 - x0 >= y1 - y0)
    split_y = ~split_p & ~split_x
    return Boxes(np.r_[boxes.group, boxes.group],
                 np.r_[x0, np.where(split_x, xm, x0)], np.r_[np.where(split_x, xm, x1), x1],
                 np.r_[y0, np.where(split_y, ym, y0)], np.r_[np.where(split_y, ym, y1), y1],
                 np.r_[p0, np.where(split_p, pm, p0)], np.r_[np.where(split_p, pm, p1), p1])
