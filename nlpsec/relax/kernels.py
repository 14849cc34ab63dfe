"""Step 3's box bounds: upper bounds of R(q, P) - λP over a box of (x, y, P) that hold
on the whole box (never samples), compiled with numba.

With R the bracket of eq. (4), q enters only through the gains a = xi0 / d_b^2 and
b = xi0 / d_e^2 (eqs. (2), (5)); over a box, a ∈ [a_lo, a_hi] and b ∈ [b_lo, b_hi]
exactly (the distance of a box to a point). Two bounds per box, the smaller kept
(:func:`box_bound`):

- :func:`box_bound_first`, first order in the box's extent in q: with
  F_b(γ) = log2(1+γ) - c_b sqrt(V(γ)) and G(γ) = -log2(1+γ) - c_e sqrt(V(γ)) (eq. (6)),
  R = F_b(aP) + G(bP). G is decreasing, so b = b_lo bounds it. F_b first falls and then
  rises in γ (with u = 1/(1+γ), dF_b/du = -1/(u ln2) + c_b u / sqrt(1-u²) changes sign
  once), so for fixed P its maximum over [a_lo, a_hi] is at an end. Over P ∈ [P0, P1],
  h(α, P) = F_b(αP) + G(b_lo P) - λP is bounded (i) by monotone pieces and (ii) by a
  line: log2(1+αP) - log2(1+b_lo P) is concave in P when α >= b_lo (its tangent at the
  middle bounds it) and convex otherwise (its chord bounds it), and -c sqrt(V(γP)) is
  convex in P (sqrt(V) is concave), so its chord bounds it; a line's maximum is at an end.
- :func:`box_bound_second`, second order in q and in P: each piece of (4) bounded by a
  tangent or a chord in the variables where it is concave or convex, and the discs of S_n
  by weak duality (its docstring). Near a slot's maximum it needs far fewer boxes.

Every quantity is rounded outward by :data:`~nlpsec.relax.slots.REL`; a NaN or infinite
input gives a NaN bound, which no caller trusts. This is the only module of nlpsec that
imports numba.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model import LN2
from .slots import REL, Slots, xy

__all__ = ["box_bound", "box_bound_first", "box_bound_second", "CHORD_MIN"]


@njit(cache=True, inline="always", error_model="numpy")
def _sqrt_v(g):
    """sqrt(V(γ)) of eq. (6) for one γ, written sqrt(γ(γ+2))/(1+γ).

    Not :func:`nlpsec.model.dispersion`: 1 - (1+γ)^-2 loses its digits at small γ, and
    the square root turns that absolute error of 1e-16 into 1e-8, far above the
    rounding margin the bounds rely on.
    """
    return math.sqrt(g * (g + 2.0)) / (1.0 + g)


def box_bound(s: Slots, lam: float, x0, x1, y0, y1, p0, p1, slot=None) -> np.ndarray:
    """An upper bound of R(q, P) - λP over each box (see the module docstring, step 3):
    the smaller of the first-order bound in q (:func:`box_bound_first`) and the
    second-order one (:func:`box_bound_second`); with ``slot`` (each box's slot), the
    latter also uses S_n's discs."""
    return np.minimum(box_bound_first(s, lam, x0, x1, y0, y1, p0, p1, slot),
                      box_bound_second(s, lam, x0, x1, y0, y1, p0, p1, slot))


def box_bound_first(s: Slots, lam: float, x0, x1, y0, y1, p0, p1, slot=None) -> np.ndarray:
    """An upper bound of R(q, P) - λP over each box from the extreme gains a, b over the
    box (module docstring, step 3): first order in the box's extent in q.

    Computed box by box in :func:`_first_kernel` (compiled by numba: the same operations
    in the same order as the numpy expressions it replaced, bit for bit on 14 million
    random boxes, 2.2-3.7 times faster; NaN wherever a term is NaN, as numpy's
    ``maximum`` propagates it)."""
    flat, _, bx, by, ex, ey = _per_box(s, np.size(x0), slot)
    out = np.empty(np.size(x0))
    _first_kernel(flat(x0), flat(x1), flat(y0), flat(y1), flat(p0), flat(p1), bx, by, ex, ey,
                  s.h2, s.xi0, s.c_b, s.c_e, float(lam), REL, LN2, out)
    return out


def _per_box(s: Slots, n: int, slot):
    """What the box-bound kernels take for ``n`` boxes: a function making any input a
    contiguous float64 array of n, the slots (None or n of them), and Bob's and Eve's
    coordinates per box (in each box's slot frame)."""
    def flat(a):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n,)))

    sl = None if slot is None else np.broadcast_to(slot, (n,))
    bx, by = (flat(a) for a in xy(s.bob, sl))
    ex, ey = (flat(a) for a in xy(s.eve, sl))
    return flat, sl, bx, by, ex, ey


@njit(cache=True, inline="always", error_model="numpy")
def _dist2_range_one(x0, x1, y0, y1, wx, wy):
    """:func:`dist2_range` of one box [x0, x1] x [y0, y1] and one point (wx, wy)."""
    dx = max(x0 - wx, wx - x1, 0.0)
    dy = max(y0 - wy, wy - y1, 0.0)
    lo = dx * dx + dy * dy
    dx = max(abs(x0 - wx), abs(x1 - wx))
    dy = max(abs(y0 - wy), abs(y1 - wy))
    return lo, dx * dx + dy * dy


@njit(cache=True, nogil=True, error_model="numpy")
def _first_kernel(x0, x1, y0, y1, p0, p1, bx, by, ex, ey, h2, xi0, c_b, c_e, lam, rel, ln2, out):
    """out[i]: :func:`box_bound_first` of box i (Bob at (bx, by)[i], Eve at (ex, ey)[i]).

    With the gains a in [a_lo, a_hi] (Bob) and b >= beta (Eve) over the box, Bob's part
    of eq. (4) F_b(γ) = log2(1+γ) - c_b sqrtV(γ) and Eve's G(γ) = -log2(1+γ) - c_e sqrtV(γ)
    (decreasing in γ), for each a in {a_lo, a_hi}: (i) monotone pieces,
    max(F_b(a P0), F_b(a P1)) + G(beta P0) - λ P0;
    (ii) a line above log2(1 + aP) - log2(1 + beta P) on [P0, P1] (its tangent at the
    middle where it is concave, a >= beta, else its chord) plus the dispersion terms at the
    ends (convex: their chord); the smaller of (i) and (ii), plus a rounding margin."""
    lo, hi = 1.0 - rel, 1.0 + rel
    for i in range(x0.shape[0]):
        q0, q1 = p0[i], p1[i]
        inputs = x0[i] + x1[i] + y0[i] + y1[i] + q0 + q1 + bx[i] + by[i] + ex[i] + ey[i]
        if not math.isfinite(inputs):   # NaN or infinite (the distances would hide a NaN): never trusted
            out[i] = math.nan
            continue
        db2_lo, db2_hi = _dist2_range_one(x0[i], x1[i], y0[i], y1[i], bx[i], by[i])
        de2_hi = _dist2_range_one(x0[i], x1[i], y0[i], y1[i], ex[i], ey[i])[1]
        a_lo = xi0 / ((db2_hi + h2) * hi) * lo
        a_hi = xi0 / ((db2_lo + h2) * lo) * hi
        beta = xi0 / ((de2_hi + h2) * hi) * lo
        pm = 0.5 * (q0 + q1)
        width = q1 - q0
        safe_w = width if width > 0 else 1.0
        lb0, lb1, lbm = math.log1p(beta * q0), math.log1p(beta * q1), math.log1p(beta * pm)
        sv_e0, sv_e1 = _sqrt_v(beta * q0), _sqrt_v(beta * q1)
        ge0 = -lb0 / ln2 - c_e * sv_e0
        ge1 = -lb1 / ln2 - c_e * sv_e1
        best = -math.inf
        nan = False
        for k in range(2):
            alpha = a_lo if k == 0 else a_hi
            la0, la1 = math.log1p(alpha * q0), math.log1p(alpha * q1)
            sa0, sa1 = _sqrt_v(alpha * q0), _sqrt_v(alpha * q1)
            fb0 = la0 / ln2 - c_b * sa0
            fb1 = la1 / ln2 - c_b * sa1
            b1 = max(fb0, fb1) + ge0 - lam * q0
            lgm = (math.log1p(alpha * pm) - lbm) / ln2
            slope = (alpha / (1.0 + alpha * pm) - beta / (1.0 + beta * pm)) / ln2
            if alpha >= beta:   # concave in P: the tangent at the middle
                t0 = lgm + slope * (q0 - pm)
                t1 = lgm + slope * (q1 - pm)
            else:               # convex: the chord
                t0 = (la0 - lb0) / ln2
                t1 = (la1 - lb1) / ln2
            disp0 = -c_b * sa0 - c_e * sv_e0
            disp1 = -c_b * sa1 - c_e * sv_e1
            b2 = max(t0 + disp0 - lam * q0, t1 + disp1 - lam * q1)
            margin = rel * (1.0 + abs(fb0) + abs(fb1) + abs(ge0) + abs(ge1) + abs(lgm)
                            + abs(slope) * safe_w + lam * q1)
            v = min(b1, b2) + margin
            # numba's max and min may drop a NaN that numpy's keep: a NaN in any term
            # makes this sum NaN, and the bound NaN (never trusted)
            chk = v + fb0 + fb1 + ge0 + ge1 + lgm + slope + t0 + t1 + disp0 + disp1 + margin
            if chk != chk:
                nan = True
            best = max(best, v)
        out[i] = math.nan if nan else best


#: Below this relative width an interval's chord slope is replaced by a derivative at
#: its end (valid: see :func:`box_bound_second`), since a difference quotient over a
#: tiny interval loses its digits.
CHORD_MIN = 1e-7


def box_bound_second(s: Slots, lam: float, x0, x1, y0, y1, p0, p1, slot=None) -> np.ndarray:
    """An upper bound of R(q, P) - λP over each box, second order in the box's extent in
    q and in P (step 3's bound is first order in q: it takes the gains a and b at two
    different corners, which near a maximum inside S_n costs thousands of boxes a slot).

    With u = d_b^2 + H^2, w = d_e^2 + H^2 (eqs. (2), (5)), X = xi0, and γ_b = XP/u,
    γ_e = XP/w, the bracket of eq. (4) is

        R = [log2(u + XP) - log2 u] - [log2(w + XP) - log2 w] - c_b sqrtV(γ_b) - c_e sqrtV(γ_e).

    Over the box, (u, w, P) lies in [u_lo, u_hi] x [w_lo, w_hi] x [P0, P1], and each
    piece has a bound that is linear in P for fixed (u, w) and linear in u (or w) for
    fixed P, each from a convexity fact:

    - log2(u + XP) is concave in (u, P): its tangent plane at the middle;
    - -log2 u is convex: its chord over [u_lo, u_hi];
    - -log2(w + XP) is convex in (w, P): the bilinear interpolation of its corner values
      (convex along each axis), i.e. at P = P0 and P = P1 its chord in w;
    - log2 w is concave: its tangent at the middle;
    - -sqrtV(γ) is convex and decreasing (sqrtV is concave, module docstring): its chord
      over γ's range, whose slope σ <= 0 multiplies γ = XP/u >= XP(2u_m - u)/u_m^2 (the
      tangent of the convex 1/u, times P >= 0); the same for Eve with w.

    The sum is linear in P for fixed q, so its maximum over P is at P0 or P1. At each,
    it is k_u u(q) + k_w w(q) + const, a separable quadratic in (x, y), maximised exactly
    per coordinate (:func:`_quad_max`). With ``slot``, the discs of S_n enter by weak
    duality: for μ >= 0, max over box ∩ {|q - c| <= r} <= max over the box of the same
    plus μ(r^2 - |q - c|^2), again separable; μ is the disc's multiplier at the point of
    its circle nearest the box centre (any μ >= 0 is valid), and the smaller of the
    bounds with and without it is kept. This is what makes boxes on S_n's edge (where
    the slots that cannot reach Bob have their maximum) cheap.

    A chord's slope over an interval narrower than ``CHORD_MIN`` of its end is replaced
    by the convex function's derivative at the upper end, which is at least the chord's
    slope: the line through the lower end with it stays above the function there.

    The work is done box by box in :func:`_second_kernel` (compiled by numba: the numpy
    expressions it replaced, in the same order, with a NaN wherever numpy had one).
    """
    n = np.size(x0)
    flat, sl, bx, by, ex, ey = _per_box(s, n, slot)
    if sl is None:   # no discs
        disc = np.zeros((0, 3, n))
    else:
        disc = np.empty((len(s.discs), 3, n))
        for k, (centre, radius) in enumerate(s.discs):
            cx, cy = xy(centre, sl)
            disc[k, 0], disc[k, 1], disc[k, 2] = flat(cx), flat(cy), flat(radius[sl])
    out = np.empty(n)
    _second_kernel(flat(x0), flat(x1), flat(y0), flat(y1), flat(p0), flat(p1), bx, by, ex, ey, disc,
                   s.h2, s.xi0, s.c_b, s.c_e, float(lam), REL, LN2, CHORD_MIN, out)
    return out


@njit(cache=True, inline="always", error_model="numpy")
def _log_chord_slope(lo, width, hi, ln2, chord_min):
    """Chord slope of -log2 on [lo, lo + width], or -log2's derivative at ``hi`` on an
    interval narrower than ``chord_min`` of ``lo`` (:func:`box_bound_second`)."""
    if width > chord_min * lo:
        return -math.log1p(width / lo) / (ln2 * width)
    return -1.0 / (hi * ln2)


@njit(cache=True, inline="always", error_model="numpy")
def _sqrt_v_chord_slope(g_lo, g_hi, chord_min):
    """Chord slope of -sqrtV on [g_lo, g_hi] (<= 0), or its derivative at g_hi on a
    narrow interval (0 at g_hi = 0)."""
    dg = g_hi - g_lo
    if dg > chord_min * g_hi:
        return -(_sqrt_v(g_hi) - _sqrt_v(g_lo)) / dg
    if g_hi > 0:
        g1 = 1.0 + g_hi
        return -1.0 / ((g1 * g1) * math.sqrt(g_hi * (g_hi + 2.0)))
    return 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _quad_max_scalar(k1, m1, k2, m2, lo, hi, k3, m3):
    """max over t in [lo, hi] of k1 (t - m1)^2 + k2 (t - m2)^2 [+ k3 (t - m3)^2, unless
    k3 = 0]: at an end, or at the vertex when the sum is concave (exact up to rounding);
    NaN if any term is."""
    if k3 == 0.0:
        k, km = k1 + k2, k1 * m1 + k2 * m2
    else:
        k, km = k1 + k2 + k3, k1 * m1 + k2 * m2 + k3 * m3
    a, b = lo - m1, lo - m2
    f_lo = k1 * (a * a) + k2 * (b * b)
    a, b = hi - m1, hi - m2
    f_hi = k1 * (a * a) + k2 * (b * b)
    if k3 != 0.0:
        c = lo - m3
        f_lo = f_lo + k3 * (c * c)
        c = hi - m3
        f_hi = f_hi + k3 * (c * c)
    best = max(f_lo, f_hi)
    if k < 0:
        v = min(max(km / k, lo), hi)
        a, b = v - m1, v - m2
        f_v = k1 * (a * a) + k2 * (b * b)
        if k3 != 0.0:
            c = v - m3
            f_v = f_v + k3 * (c * c)
        best = max(best, f_v)
        if f_v != f_v or v != v:
            return math.nan
    if f_lo != f_lo or f_hi != f_hi:
        return math.nan
    return best


@njit(cache=True, nogil=True, error_model="numpy")
def _second_kernel(x0, x1, y0, y1, p0, p1, bx, by, ex, ey, disc, h, X, c_b, c_e, lam, rel, ln2,
                   chord_min, out):
    """out[i]: :func:`box_bound_second` of box i; ``disc`` (discs, 3, boxes): each disc's
    centre x, y and radius per box (none: the bound without S_n's discs)."""
    for i in range(x0.shape[0]):
        inputs = x0[i] + x1[i] + y0[i] + y1[i] + p0[i] + p1[i] + bx[i] + by[i] + ex[i] + ey[i]
        if not math.isfinite(inputs):   # NaN or infinite: never trusted
            out[i] = math.nan
            continue
        db_lo, db_hi = _dist2_range_one(x0[i], x1[i], y0[i], y1[i], bx[i], by[i])
        de_lo, de_hi = _dist2_range_one(x0[i], x1[i], y0[i], y1[i], ex[i], ey[i])
        q0, q1 = p0[i], p1[i]
        u_lo, u_hi, w_lo, w_hi = db_lo + h, db_hi + h, de_lo + h, de_hi + h
        du, dw = u_hi - u_lo, w_hi - w_lo
        u_m, w_m, p_m = 0.5 * (u_lo + u_hi), 0.5 * (w_lo + w_hi), 0.5 * (q0 + q1)
        k_logu = _log_chord_slope(u_lo, du, u_hi, ln2, chord_min)
        k_logw = 1.0 / (w_m * ln2)
        r1 = 1.0 / ((u_m + X * p_m) * ln2)
        gb_lo, gb_hi, ge_lo, ge_hi = X * q0 / u_hi, X * q1 / u_lo, X * q0 / w_hi, X * q1 / w_lo
        sb = _sqrt_v_chord_slope(gb_lo, gb_hi, chord_min)
        se = _sqrt_v_chord_slope(ge_lo, ge_hi, chord_min)
        xc, yc = 0.5 * (x0[i] + x1[i]), 0.5 * (y0[i] + y1[i])
        big = 1.0 + max(max(abs(x0[i]), abs(x1[i])), max(abs(y0[i]), abs(y1[i])))
        best = -math.inf
        nan = False
        for e in range(2):   # both power ends
            pe = q0 if e == 0 else q1
            base = w_lo + X * pe
            k_w_pe = _log_chord_slope(base, dw, w_hi + X * pe, ln2, chord_min)
            ku = r1 + k_logu - c_b * sb * X * pe / (u_m * u_m)
            kw = k_w_pe + k_logw - c_e * se * X * pe / (w_m * w_m)
            c = (math.log2(u_m + X * p_m) + r1 * (X * (pe - p_m) - u_m) - math.log2(u_lo) - k_logu * u_lo
                 + math.log2(w_m) - k_logw * w_m - math.log2(base) - k_w_pe * w_lo
                 - c_b * (_sqrt_v(gb_lo) + sb * (gb_lo - 2.0 * X * pe / u_m))
                 - c_e * (_sqrt_v(ge_lo) + se * (ge_lo - 2.0 * X * pe / w_m)) - lam * pe + (ku + kw) * h)
            margin = 10.0 * rel * (1.0 + 2.0 * abs(math.log2(u_hi + X * q1)) + 2.0 * abs(math.log2(w_hi + X * q1))
                                   + (c_b + c_e) * (1.0 + abs(sb) * gb_hi + abs(se) * ge_hi) + lam * q1
                                   + abs(ku) * u_hi + abs(kw) * w_hi)
            val = (c + _quad_max_scalar(ku, bx[i], kw, ex[i], x0[i], x1[i], 0.0, 0.0)
                   + _quad_max_scalar(ku, by[i], kw, ey[i], y0[i], y1[i], 0.0, 0.0))
            if val != val:   # numba's min below may drop a NaN that numpy's keeps
                nan = True
            for k in range(disc.shape[0]):
                cx, cy, r = disc[k, 0, i], disc[k, 1, i], disc[k, 2, i]
                far2 = _dist2_range_one(x0[i], x1[i], y0[i], y1[i], cx, cy)[1]
                # only boxes that reach outside the disc gain from its multiplier, and only
                # discs far wider than the coordinates' rounding
                if not (far2 > r * r and r > 1e-6 * (big + abs(cx) + abs(cy))):
                    continue
                ddx, ddy = xc - cx, yc - cy
                d = math.hypot(ddx, ddy)
                if d > 0:
                    nx, ny = ddx / d, ddy / d
                else:
                    nx, ny = 1.0, 0.0
                qx, qy = cx + r * nx, cy + r * ny
                grad_n = 2.0 * ((ku * (qx - bx[i]) + kw * (qx - ex[i])) * nx
                                + (ku * (qy - by[i]) + kw * (qy - ey[i])) * ny)
                mu = max(0.0, grad_n / (2.0 * r))
                if not math.isfinite(mu):
                    mu = 0.0
                alt = (c + mu * r * r + _quad_max_scalar(ku, bx[i], kw, ex[i], x0[i], x1[i], -mu, cx)
                       + _quad_max_scalar(ku, by[i], kw, ey[i], y0[i], y1[i], -mu, cy))
                span = r + math.sqrt(far2)
                alt = alt + 20.0 * rel * mu * span * span
                if alt != alt:
                    nan = True
                val = min(val, alt)
            val = val + margin
            if val != val or c != c or margin != margin:
                nan = True
            best = max(best, val)
        out[i] = math.nan if nan else best
