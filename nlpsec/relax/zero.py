"""Zero certificates: scenarios where no design has a positive secrecy rate.

Where every reachable point is at least as close to Eve as to Bob, or where the rate of
eq. (4) is certified <= 0 at every reachable point and every power, the optimum of (7)
is exactly 0. The ordinary bound cannot say so: its boxes at P = 0 are worth 0 plus
their rounding margins (about 1e-11 to 1e-9), so it stops just above 0.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..model import LN2
from .boxes import Boxes, bisect, feasible_point, initial_boxes, misses_discs
from .kernels import box_bound
from .slots import REL, Slots, dist2_range, xy

__all__ = ["ZERO_TRY", "eve_closer_everywhere", "rate_never_positive", "rate_ceiling"]

#: A bound at most this [bits/channel use] is tried for an exact 0
#: (:func:`rate_never_positive`): tolerances and margins alone give about 1e-11 to 1e-9.
ZERO_TRY = 1e-6


def rate_ceiling(s: Slots) -> float:
    """An upper bound [bits/channel use] of the bracket R(q, P) of eq. (4) at every
    position q and every power P >= 0, from the distance δ between Bob and Eve alone.

    Horizontally, d_e <= d_b + δ (triangle inequality), so b = xi0 / (d_e^2 + H^2) >=
    xi0 / ((d_b + δ)^2 + H^2), and where a > b, log2(1 + aP) - log2(1 + bP) <= log2(a / b)
    <= log2(((d_b + δ)^2 + H^2) / (d_b^2 + H^2)) = log2(1 + (2 d_b δ + δ^2) / (d_b^2 + H^2))
    <= log2(1 + δ / H + δ^2 / H^2) (as 2 d_b H <= d_b^2 + H^2); where a <= b the log terms
    are <= 0; the dispersion terms only subtract. Rounded outward. Where Bob and Eve
    (nearly) coincide, this settles the optimum at once, where boxes would have to become
    tiny to show that the rate is (nearly) 0 everywhere.
    """
    delta = float(np.hypot(*(s.eve - s.bob))) * (1.0 + REL)
    r = delta / math.sqrt(s.h2) * (1.0 + REL)
    return math.log1p(r + r * r) / LN2 * (1.0 + REL) + 1e-300


def eve_closer_everywhere(s: Slots) -> bool:
    """True when every slot's (widened) reachable set lies where |q - w_e| <= |q - w_b|.

    There b >= a, so log2(1 + aP) - log2(1 + bP) <= 0 for every P >= 0, and the
    dispersion terms of (4) only subtract (Q^-1(eps) > 0 for eps < 1/2, which
    :class:`~nlpsec.scenario.Scenario` enforces): every slot's rate is <= 0, so the AESR
    of every feasible design is exactly 0. The half-plane is
    {q : (q - m) . u >= 0}, m the midpoint of Bob and Eve, u the unit vector from Bob to
    Eve; the minimum of (q - m) . u over the intersection of two discs is at one disc's
    own minimiser (if it lies in the other disc) or at a crossing point of the circles.
    A margin of 1e-7 of the geometry's scale absorbs rounding (nearly tangent circles
    lose about 1e-8 of a radius in their crossing points).
    """
    d = s.eve - s.bob
    dist = float(np.hypot(*d))
    if dist == 0.0:
        return True       # a = b everywhere: the log terms cancel
    u = d / dist
    m = 0.5 * (s.bob + s.eve)
    (c1, r1), (c2, r2) = s.discs
    scale = 1.0 + dist + float(np.max(r1)) + float(np.max(r2)) + float(np.max(np.abs(np.r_[c1, c2, m])))
    margin = 1e-7 * scale   # the crossing points of nearly tangent circles lose ~1e-8 r
    cc = c2 - c1
    D = float(np.hypot(*cc))
    for n in range(s.N):
        cands = []
        for (ca, ra), (cb, rb) in (((c1, r1[n]), (c2, r2[n])), ((c2, r2[n]), (c1, r1[n]))):
            p = ca - ra * u
            if np.hypot(*(p - cb)) <= rb:
                cands.append(p)
        if D > 0 and abs(r1[n] - r2[n]) <= D <= r1[n] + r2[n]:
            a = (r1[n] ** 2 - r2[n] ** 2 + D * D) / (2 * D)
            h = math.sqrt(max(r1[n] ** 2 - a * a, 0.0))
            base = c1 + a * cc / D
            perp = np.array([-cc[1], cc[0]]) / D
            cands += [base + h * perp, base - h * perp]
        if not cands:
            # one disc inside the other: its own minimiser is the candidate
            small = (c1, r1[n]) if r1[n] <= r2[n] else (c2, r2[n])
            cands.append(small[0] - small[1] * u)
        if min(float((p - m) @ u) for p in cands) < margin:
            return False
    return True


def rate_never_positive(s: Slots, max_examined: int = 400_000, deadline: float | None = None) -> bool:
    """True when R(q, P) <= 0 is certified for every slot, every q of its (widened)
    reachable set and every 0 <= P <= P_max (then every feasible design has AESR 0
    exactly); False when it is not (a point with R > 0, or the budget spent).

    Branch and bound over boxes of (x, y, P) at λ = 0. A box is done when its bound
    (:func:`box_bound`, margins included) is < 0, or, for a box [.] x [0, P1], when

        (a_hi - b_lo)^+ sqrt(P1) / ln 2 < c_b min_{a = a_lo, a_hi} sqrt(2a) / (1 + a P1)   (rounded outward):

    with log2((1+aP)/(1+bP)) <= (a-b)^+ P / ln 2 and sqrtV(γ) >= sqrt(2γ)/(1+γ), every
    P in (0, P1] has R <= sqrt(P) [(a_hi - b_lo)^+ sqrt(P1)/ln 2 - c_b sqrt(2a)/(1 + a P1)]
    < 0 (sqrt(2a)/(1 + a P1) rises and then falls in a, so its least value over
    [a_lo, a_hi] is at an end; Eve's dispersion term only subtracts), and R = 0 at P = 0.
    This is where the ordinary bound cannot reach exactly 0: for finite L the rate falls below 0 near
    P = 0 with infinite slope, but every box at P = 0 is worth 0 plus its rounding margin.
    """
    if not s.c_b > 0.0:
        # L = inf: no dispersion term, so no box at P = 0 can pass (its bound is its margin
        # above 0); the rate is <= 0 everywhere only where Eve is closer everywhere, which
        # eve_closer_everywhere decides exactly
        return False
    slot = np.arange(s.N)
    first = initial_boxes(s, slot)
    x0, x1, y0, y1, p0, p1 = first.extent
    slot = slot[first.group]
    lo, hi = 1.0 - 1e3 * REL, 1.0 + 1e3 * REL
    examined = 0
    while slot.size:
        keep = ~misses_discs(s, slot, x0, x1, y0, y1)
        slot, x0, x1, y0, y1, p0, p1 = (a[keep] for a in (slot, x0, x1, y0, y1, p0, p1))
        if slot.size == 0:
            break
        examined += slot.size
        cx, cy, ok = feasible_point(s, slot, 0.5 * (x0 + x1), 0.5 * (y0 + y1))
        if np.any(ok & (s.rate(cx, cy, np.where(ok, p1, 0.0), slot) > 0)):
            return False
        if examined > max_examined or (deadline is not None and time.perf_counter() > deadline):
            return False
        ub = box_bound(s, 0.0, x0, x1, y0, y1, p0, p1, slot)
        db_lo, db_hi = dist2_range(x0, x1, y0, y1, xy(s.bob, slot))
        _, de_hi = dist2_range(x0, x1, y0, y1, xy(s.eve, slot))
        a_hi = s.xi0 / ((db_lo + s.h2) * lo) * hi
        a_lo = s.xi0 / ((db_hi + s.h2) * hi) * lo
        b_lo = s.xi0 / ((de_hi + s.h2) * hi) * lo
        rise = np.maximum(a_hi - b_lo, 0.0) * np.sqrt(p1) / LN2 * hi
        # sqrt(2a)/(1 + a P1) rises and then falls in a: its least over [a_lo, a_hi] is at an end
        fall = s.c_b * np.minimum(np.sqrt(2.0 * a_lo) / (1.0 + a_lo * p1 * hi),
                                  np.sqrt(2.0 * a_hi) / (1.0 + a_hi * p1 * hi)) * lo
        near_zero = (p0 == 0.0) & (rise < fall)
        done = (ub < 0.0) | near_zero
        if np.any(np.isnan(ub) & ~near_zero):
            return False
        live = ~done
        slot, x0, x1, y0, y1, p0, p1 = (a[live] for a in (slot, x0, x1, y0, y1, p0, p1))
        x0, x1, y0, y1, p0, p1 = bisect(s, 0.0, slot, Boxes(slot, x0, x1, y0, y1, p0, p1)).extent
        slot = np.r_[slot, slot]
    return True
