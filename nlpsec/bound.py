"""A certified upper bound on the optimal AESR of problem (7) ``P1``.

Both backends are local methods; this module bounds what *any* feasible design can
reach, so ``(bound - AESR) / bound`` is a distance from the global optimum.

The bound is built in relaxation steps, each valid under exact arithmetic:

1. **Reachable sets** (relaxes the mobility constraints (1a), (1b)). Slot n (1-based)
   of any feasible trajectory lies in
   S_n = {q : |q - q_I| <= (n-1) v_max dt} ∩ {q : |q - q_F| <= (N-n) v_max dt}
   (triangle inequality on the moves). Replacing the trajectory by independent points
   q_n ∈ S_n can only raise the maximum.
2. **Lagrangian dual of the average-power budget (3a)**. For every λ >= 0 [1/W],
   mean_n R_n <= λ P_bar + mean_n (R_n - λ P_n) for every feasible design, so

       AESR* <= (1 - eps_b) [ λ P_bar + mean_n g_n(λ) ],
       g_n(λ) = max_{q ∈ S_n, 0 <= P <= P_max} [R_s(q, P)]^+ - λ P
              = max(0, max_{q ∈ S_n, 0 <= P <= P_max} R(q, P) - λ P),

   with R the bracket of eq. (4) and R_s = [R]^+ (the second form holds because P = 0
   gives 0). The right-hand side is convex in λ. It is minimised by bisection on the
   sign of a subgradient, P_bar - mean_n P_n(λ), using coarse branch and bounds; the
   final λ is certified at the fine tolerance. Every λ tried is a valid bound and the
   smallest is kept, so the search only affects tightness, never validity.
3. **Branch and bound per slot** for g_n(λ) over boxes of (x, y, P), with upper bounds
   that are valid on the whole box (never samples):

   - q enters R only through a = xi0 / d_b^2 and b = xi0 / d_e^2 (eqs. (2), (5)); over a
     box, a ∈ [a_lo, a_hi] and b ∈ [b_lo, b_hi] exactly (distance of a box to a point).
   - With F_b(γ) = log2(1+γ) - c_b sqrt(V(γ)) and G(γ) = -log2(1+γ) - c_e sqrt(V(γ))
     (eq. (6)), R = F_b(aP) + G(bP). G is decreasing, so b = b_lo bounds it. F_b is
     first decreasing and then increasing in γ (with u = 1/(1+γ), dF_b/du =
     -1/(u ln2) + c_b u / sqrt(1-u²) changes sign once), so for fixed P its maximum over
     a ∈ [a_lo, a_hi] is at a_lo or a_hi. Hence max over the box ≤ the larger of
     max_P h(a_lo, ·) and max_P h(a_hi, ·), with h(α, P) = F_b(αP) + G(b_lo P) - λP.
   - Over P ∈ [P0, P1], h(α, ·) is bounded two ways and the smaller is kept:
     (i) by monotone pieces, max(F_b(αP0), F_b(αP1)) + G(b_lo P0) - λP0; (ii) by a line:
     log2(1+αP) - log2(1+b_lo P) is concave in P when α >= b_lo (its tangent at the
     middle bounds it) and convex otherwise (its chord bounds it), and
     -c sqrt(V(γ P)) is convex in P (sqrt(V) = sqrt(γ(γ+2))/(1+γ) is concave: its
     derivative 1/((1+γ)² sqrt(γ(γ+2))) decreases), so its chord bounds it; a line's
     maximum is at an end. Bound (ii) is second-order accurate in the P-width.

   - Both are first order in the box's extent in q: a and b are taken at different
     corners. Near a slot's maximum that costs tens of thousands of boxes (paper
     geometry, T = 60 s: 45-62k boxes in a slot at the hover point or at the tip of its
     set). So each box also gets a bound that is second order in q and in P
     (:func:`_box_bound_second`: each piece of (4) bounded by a tangent or a chord, in
     the variables where it is concave or convex, and the discs of S_n by weak duality),
     and the smaller is kept; it is computed only for the boxes the first one cannot
     drop. The same slots then take 430-810 boxes.

   A box is dropped when it misses one of S_n's two discs, or when its bound is within
   the tolerance of the best feasible value found in that slot; the slot's certified
   value is the largest bound of any box it dropped that way (so pruning never depends
   on the incumbent being exact).

4. **Pivot search** (short flights). When the slots' relaxed optima are more than
   1.5 moves apart (the UAV must turn before it reaches Bob, and each slot's best point
   is the tip of its own reachable set), step 1 is loose around the turn. Then one
   slot m is branched on: the cells C of a partition of S_m's bounding box each give a
   bound with the extra constraint dist(q_n, C) <= |n - m| v_max dt for the slots within
   ``PIVOT_WINDOW`` of m (the others keep their step-3 bound, which is valid for a
   smaller set too), and the largest over the cells bounds every trajectory, since each
   passes through one cell. Cells are split best first (the largest bound in four),
   ``pivot_evals`` cells in all; a cell that misses S_m or empties a slot's set holds no
   trajectory. The result is kept only if it is below the step-3 bound.

Floating point: distances, gains and bounds are rounded outward by relative margins
(``_REL``) far above the few ulps numpy's operations lose. Feasible designs as accepted
by :func:`nlpsec.model.check_feasible` may exceed each constraint by ``feas_tol``
relative; the relaxation is widened by the same amount (disc radii, P_max, P_bar), so the
bound holds for every design that check accepts, not only for exactly feasible ones.

Symbols: ``S_n`` reachable set of slot n; ``λ`` ("lam") multiplier of (3a) [1/W];
``g_n`` per-slot dual value [bits/channel use]; ``a, b`` channel gains xi0/d² [1/W].
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .model import LN2, dispersion_coefficients, rate_bracket, snr
from .scenario import Scenario

__all__ = ["Bound", "BOUND_STATUSES", "upper_bound"]

#: ``optimal``: the branch and bound of every slot at the reported λ closed to the
#: tolerance. ``max_iter``: a box or round limit stopped it, ``time_limit``: the clock
#: did; either way the value is still a valid (looser) bound. ``solver_error``: a
#: non-finite number appeared; ``value`` is inf.
BOUND_STATUSES = ("optimal", "max_iter", "time_limit", "solver_error")

# Relative outward-rounding margin on every computed quantity (numpy's elementary
# functions are accurate to a few ulps, 2.2e-16 each; this is 10^5 times that).
_REL = 1e-11
#: Tolerance of the branch and bounds that only steer the λ search.
COARSE_RTOL = 1e-3
#: Tolerance of the branch and bounds of the pivot cells (many cells, each a full bound).
PIVOT_RTOL = 2e-4
# Initial boxes per group: a 4 x 4 grid in q times 4 power intervals.
_SPLITS_Q = 4
_SPLITS_P = 4
#: Slots within this many slots of the pivot get the pivot's constraint.
PIVOT_WINDOW = 6
#: A bound at most this [bits/channel use] is tried for an exact 0
#: (:func:`_rate_never_positive`): tolerances and margins alone give about 1e-11 to 1e-9.
ZERO_TRY = 1e-6
#: Pivot cells split per round of the pivot search (best first).
PIVOT_BATCH = 4


@dataclass(frozen=True)
class Bound:
    """A certified upper bound on the optimal AESR of (7) for ``scenario``.

    Attributes
    ----------
    value : float
        The bound [bits/channel use]: every feasible design's AESR is <= value.
    status : str
        One of :data:`BOUND_STATUSES`.
    lam : float
        The multiplier λ of (3a) [1/W] at which ``value`` was certified.
    slot_values : ndarray (N,)
        Certified upper bounds on g_n(λ) [bits/channel use].
    slot_lower : ndarray (N,)
        Best feasible values of the slot problems found (so ``slot_values - slot_lower``
        is each slot's branch-and-bound gap).
    params : dict
        The method's parameters (tolerances, limits, the λ tried) and what it did:
        ``dual_value`` (the bound of steps 1-3) and, when the pivot search ran,
        ``pivot_slot``, ``pivot_value``, ``pivot_evaluated`` (cells) and ``pivot_cells``
        (leaves left).
    boxes : int
        Boxes examined by all branch and bounds.
    wall_time : float
        [s].
    """

    value: float
    status: str
    lam: float
    slot_values: np.ndarray = field(repr=False)
    slot_lower: np.ndarray = field(repr=False)
    params: dict = field(repr=False)
    boxes: int
    wall_time: float
    message: str = ""
    scenario: Scenario | None = field(default=None, repr=False)
    #: (N, 3): each slot's best feasible point of its slot problem, x [m], y [m], P [W]
    #: (x, y NaN and P 0 where none was found); a primal search can start from these.
    slot_points: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        return {
            "value": self.value, "status": self.status, "message": self.message,
            "lam": self.lam, "boxes": self.boxes, "wall_time": self.wall_time,
            "params": dict(self.params),
            "slot_values": [float(v) for v in self.slot_values],
            "slot_lower": [float(v) for v in self.slot_lower],
        }


# ---------------------------------------------------------------------------
# Scalar pieces of eq. (4), compiled for the box bounds' kernels
# ---------------------------------------------------------------------------

@njit(cache=True, inline="always", error_model="numpy")
def _sqrt_v(g):
    """sqrt(V(γ)) of eq. (6) for one γ, written sqrt(γ(γ+2))/(1+γ).

    Not :func:`nlpsec.model.dispersion`: 1 - (1+γ)^-2 loses its digits at small γ, and
    the square root turns that absolute error of 1e-16 into 1e-8, far above the
    rounding margin the bounds rely on.
    """
    return math.sqrt(g * (g + 2.0)) / (1.0 + g)


@dataclass(frozen=True)
class _Slots:
    """The per-slot relaxation of one scenario: discs, power range, coefficients."""

    N: int
    discs: tuple             # ((centre (2,) [m], radius per slot (N,) [m]), ...): S_n
    bob: np.ndarray
    eve: np.ndarray
    h2: float                # H^2 [m^2]
    xi0: float               # [1/W]
    p_max: float             # [W], widened by feas_tol
    p_avg: float             # [W], widened by feas_tol
    c_b: float
    c_e: float
    step_relaxed: float      # longest move v_max dt, widened by feas_tol [m]
    scenario: Scenario
    #: (cos θ, sin θ) per slot, arrays (N,), when each slot's positions are in a frame
    #: rotated by its θ (:mod:`nlpsec.chain`'s cells aligned with the motion); bob, eve
    #: and the discs' centres are then arrays (N, 2), each row in its slot's frame
    frame: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def of(cls, scenario: Scenario, feas_tol: float) -> "_Slots":
        n = scenario.N
        step = scenario.step
        k = np.arange(n, dtype=float)
        # check_feasible allows `feas_tol*step` per move and at each end point.
        grow = (1.0 + feas_tol) * step
        r_i = k * grow + feas_tol * step
        r_f = (n - 1 - k) * grow + feas_tol * step
        c_b, c_e = dispersion_coefficients(scenario)
        discs = ((np.asarray(scenario.q_start, float), r_i * (1 + _REL)),
                 (np.asarray(scenario.q_end, float), r_f * (1 + _REL)))
        return cls(
            N=n, discs=discs, bob=np.asarray(scenario.bob, float), eve=np.asarray(scenario.eve, float),
            h2=scenario.H**2, xi0=scenario.xi0,
            p_max=scenario.p_max * (1.0 + feas_tol), p_avg=scenario.p_avg * (1.0 + feas_tol),
            c_b=c_b, c_e=c_e, step_relaxed=grow, scenario=scenario,
        )

    def bounding_box(self) -> tuple[np.ndarray, ...]:
        """(x_lo, x_hi, y_lo, y_hi) [m] per slot: the bounding box of S_n (both discs)."""
        cs = [(_xy(c, slice(None)), r) for c, r in self.discs]
        return (np.max([c[0] - r for c, r in cs], axis=0), np.min([c[0] + r for c, r in cs], axis=0),
                np.max([c[1] - r for c, r in cs], axis=0), np.min([c[1] + r for c, r in cs], axis=0))

    def rate(self, x, y, p, slot=None):
        """The bracket R(q, P) of eq. (4) at points (x, y) [m] of slots ``slot``, P [W], by
        the exact model (used for the feasible values only, never for a bound)."""
        if self.frame is not None:
            c, sn = self.frame[0][slot], self.frame[1][slot]
            x, y = c * x - sn * y, sn * x + c * y
        g_b, g_e = snr(self.scenario, np.stack([x, y], axis=-1), p)
        return rate_bracket(g_b, g_e, self.c_b, self.c_e)


def _xy(point, slot):
    """(x, y) of a point given once (2,), or per slot (N, 2) (frames along the motion,
    :attr:`_Slots.frame`), then taken at ``slot``."""
    point = np.asarray(point)
    return (point[0], point[1]) if point.ndim == 1 else (point[slot, 0], point[slot, 1])


def _dist2_range(x0, x1, y0, y1, w):
    """Exact [min, max] of |q - w|^2 over the box [x0, x1] x [y0, y1]."""
    dx_lo = np.maximum(np.maximum(x0 - w[0], w[0] - x1), 0.0)
    dy_lo = np.maximum(np.maximum(y0 - w[1], w[1] - y1), 0.0)
    dx_hi = np.maximum(np.abs(x0 - w[0]), np.abs(x1 - w[0]))
    dy_hi = np.maximum(np.abs(y0 - w[1]), np.abs(y1 - w[1]))
    return dx_lo**2 + dy_lo**2, dx_hi**2 + dy_hi**2


def _box_bound(s: _Slots, lam: float, x0, x1, y0, y1, p0, p1, slot=None) -> np.ndarray:
    """An upper bound of R(q, P) - λP over each box (see the module docstring, step 3):
    the smaller of the first-order bound in q (:func:`_box_bound_first`) and the
    second-order one (:func:`_box_bound_second`); with ``slot`` (each box's slot), the
    latter also uses S_n's discs."""
    return np.minimum(_box_bound_first(s, lam, x0, x1, y0, y1, p0, p1, slot),
                      _box_bound_second(s, lam, x0, x1, y0, y1, p0, p1, slot))


def _box_bound_first(s: _Slots, lam: float, x0, x1, y0, y1, p0, p1, slot=None) -> np.ndarray:
    """An upper bound of R(q, P) - λP over each box from the extreme gains a, b over the
    box (module docstring, step 3): first order in the box's extent in q.

    Computed box by box in :func:`_first_kernel` (compiled by numba: the same operations
    in the same order as the numpy expressions it replaced, bit for bit on 14 million
    random boxes, 2.2-3.7 times faster; NaN wherever a term is NaN, as numpy's
    ``maximum`` propagates it)."""
    flat, _, bx, by, ex, ey = _per_box(s, np.size(x0), slot)
    out = np.empty(np.size(x0))
    _first_kernel(flat(x0), flat(x1), flat(y0), flat(y1), flat(p0), flat(p1), bx, by, ex, ey,
                  s.h2, s.xi0, s.c_b, s.c_e, float(lam), _REL, LN2, out)
    return out


def _per_box(s: _Slots, n: int, slot):
    """What the box-bound kernels take for ``n`` boxes: a function making any input a
    contiguous float64 array of n, the slots (None or n of them), and Bob's and Eve's
    coordinates per box (in each box's slot frame)."""
    def flat(a):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n,)))

    sl = None if slot is None else np.broadcast_to(slot, (n,))
    bx, by = (flat(a) for a in _xy(s.bob, sl))
    ex, ey = (flat(a) for a in _xy(s.eve, sl))
    return flat, sl, bx, by, ex, ey


@njit(cache=True, inline="always", error_model="numpy")
def _dist2_range_one(x0, x1, y0, y1, wx, wy):
    """:func:`_dist2_range` of one box [x0, x1] x [y0, y1] and one point (wx, wy)."""
    dx = max(x0 - wx, wx - x1, 0.0)
    dy = max(y0 - wy, wy - y1, 0.0)
    lo = dx * dx + dy * dy
    dx = max(abs(x0 - wx), abs(x1 - wx))
    dy = max(abs(y0 - wy), abs(y1 - wy))
    return lo, dx * dx + dy * dy


@njit(cache=True, nogil=True, error_model="numpy")
def _first_kernel(x0, x1, y0, y1, p0, p1, bx, by, ex, ey, h2, xi0, c_b, c_e, lam, rel, ln2, out):
    """out[i]: :func:`_box_bound_first` of box i (Bob at (bx, by)[i], Eve at (ex, ey)[i]).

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
#: its end (valid: see :func:`_box_bound_second`), since a difference quotient over a
#: tiny interval loses its digits.
_CHORD_MIN = 1e-7


def _box_bound_second(s: _Slots, lam: float, x0, x1, y0, y1, p0, p1, slot=None) -> np.ndarray:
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

    A chord's slope over an interval narrower than ``_CHORD_MIN`` of its end is replaced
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
            cx, cy = _xy(centre, sl)
            disc[k, 0], disc[k, 1], disc[k, 2] = flat(cx), flat(cy), flat(radius[sl])
    out = np.empty(n)
    _second_kernel(flat(x0), flat(x1), flat(y0), flat(y1), flat(p0), flat(p1), bx, by, ex, ey, disc,
                   s.h2, s.xi0, s.c_b, s.c_e, float(lam), _REL, LN2, _CHORD_MIN, out)
    return out


@njit(cache=True, inline="always", error_model="numpy")
def _log_chord_slope(lo, width, hi, ln2, chord_min):
    """Chord slope of -log2 on [lo, lo + width], or -log2's derivative at ``hi`` on an
    interval narrower than ``chord_min`` of ``lo`` (:func:`_box_bound_second`)."""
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
    """out[i]: :func:`_box_bound_second` of box i; ``disc`` (discs, 3, boxes): each disc's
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


def _box_dist2(x0, x1, y0, y1, bx0, bx1, by0, by1):
    """Exact squared distance between boxes [x0, x1] x [y0, y1] and [bx0, bx1] x [by0, by1]."""
    dx = np.maximum(np.maximum(bx0 - x1, x0 - bx1), 0.0)
    dy = np.maximum(np.maximum(by0 - y1, y0 - by1), 0.0)
    return dx * dx + dy * dy


def _misses_discs(s: _Slots, slot, x0, x1, y0, y1, pivot=None) -> np.ndarray:
    """True where the box certainly misses S_n (farther than a radius from a centre),
    or, with ``pivot`` = (bx0, bx1, by0, by1, rho) per box, is farther than rho from the
    pivot box."""
    miss = np.zeros(np.shape(x0), dtype=bool)
    # an absolute pad for the rounding of the coordinates themselves: the end slots' discs
    # have radii of feas_tol * v_max dt (5e-7 m at dt = 0.05 s), far below 1e-11 of a
    # coordinate of 1e4 m
    big = np.maximum(np.maximum(np.abs(x0), np.abs(x1)), np.maximum(np.abs(y0), np.abs(y1)))
    for c, r in s.discs:
        c = _xy(c, slot)
        d2, _ = _dist2_range(x0, x1, y0, y1, c)
        pad = 1e-13 * (1.0 + big + np.abs(c[0]) + np.abs(c[1]))
        miss |= d2 * (1 - _REL) > (r[slot] + pad) ** 2
    if pivot is not None:
        bx0, bx1, by0, by1, rho = pivot
        miss |= _box_dist2(x0, x1, y0, y1, bx0, bx1, by0, by1) * (1 - _REL) > rho**2
    return miss


def _feasible_point(s: _Slots, slot, x, y, pivot=None, sweeps: int = 4):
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


def _project_once(s: _Slots, slot, x, y, pivot=None):
    """One sweep of :func:`_feasible_point`: the pivot set, then each disc."""
    if pivot is not None:
        bx0, bx1, by0, by1, rho = pivot
        nx, ny = np.clip(x, bx0, bx1), np.clip(y, by0, by1)
        d = np.hypot(x - nx, y - ny)
        out = d > rho
        f = np.where(out, rho / np.where(out, d, 1.0) * (1 - 1e-12), 1.0)
        x, y = nx + (x - nx) * f, ny + (y - ny) * f
    for c, r in s.discs:
        c = _xy(c, slot)
        r = r[slot] / (1 + _REL)
        dx, dy = x - c[0], y - c[1]
        d = np.hypot(dx, dy)
        out = d > r
        f = np.where(out, r / np.where(out, d, 1.0) * (1 - 1e-12), 1.0)
        x, y = c[0] + dx * f, c[1] + dy * f
    ok = np.ones(np.shape(x), dtype=bool)
    for c, r in s.discs:
        c = _xy(c, slot)
        ok &= (x - c[0]) ** 2 + (y - c[1]) ** 2 <= (r[slot] / (1 + _REL)) ** 2
    if pivot is not None:
        bx0, bx1, by0, by1, rho = pivot
        ok &= _box_dist2(x, x, y, y, bx0, bx1, by0, by1) <= (rho / (1 + _REL)) ** 2
    return x, y, ok


def _initial_boxes(s: _Slots, g_slot, g_pivot=None, splits_q: int = _SPLITS_Q):
    """``splits_q``^2 * _SPLITS_P boxes per group covering S_n's bounding box (intersected
    with the pivot set's) x [0, P_max]."""
    splits_p = _SPLITS_P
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
    p0, p1 = cut(np.zeros(g_slot.size), np.full(g_slot.size, s.p_max), tp, ip, splits_p - 1)
    return grp, x0, x1, y0, y1, p0, p1


def _branch_and_bound(s: _Slots, lam: float, g_slot, *, rtol: float, atol: float,
                      max_boxes: int, max_rounds: int, g_pivot=None, splits_q: int = _SPLITS_Q,
                      deadline: float | None = None, max_per_group: int | None = None,
                      split_by_first: bool = False):
    """Certified bounds on max over q ∈ S_n, 0 <= P <= P_max of [R(q, P)]^+ - λP
    (step 3), for each group g: slot n = ``g_slot[g]``; with ``g_pivot`` = (bx0, bx1,
    by0, by1, rho) arrays, group g also requires q within rho[g] of the box
    [bx0, bx1] x [by0, by1] (see :func:`_pivot_search`).

    Returns a dict with, per group, ``upper``, ``lower`` (values of feasible points) and
    the point of the lower value (``arg_x``, ``arg_y``, ``arg_p``), plus ``boxes``
    examined and ``closed`` (False if a limit stopped the search; ``upper`` is still
    valid). A group whose set is empty gets ``upper = -inf``. ``deadline`` (a
    ``time.perf_counter()`` value) stops the search like ``max_boxes`` does;
    ``max_per_group`` stops it for each group that has
    kept that many boxes open over its rounds (they count at their bounds), so that one hard
    group cannot spend the others' share (a chain cell shrunk to a sliver of 1e-7 m
    where no feasible point is found took 250k boxes and more). ``split_by_first``: boxes
    are bisected by the first-order bound alone (:func:`_bisect`), for small boxes such as
    the chain's cells.
    """
    grp, x0, x1, y0, y1, p0, p1 = _initial_boxes(s, g_slot, g_pivot, splits_q)
    lower = np.full(g_slot.size, -np.inf)
    arg_p = np.zeros(g_slot.size)
    arg_x = np.full(g_slot.size, np.nan)
    arg_y = np.full(g_slot.size, np.nan)
    upper = np.full(g_slot.size, -np.inf)   # largest bound of a box dropped for being close
    empty = np.ones(g_slot.size, dtype=bool)
    examined = 0
    spent = np.zeros(g_slot.size, dtype=np.int64)   # boxes kept open per group so far
    closed = True
    for _ in range(max_rounds):
        slot = g_slot[grp]
        piv = None if g_pivot is None else tuple(a[grp] for a in g_pivot)
        keep = ~_misses_discs(s, slot, x0, x1, y0, y1, piv)
        grp, slot, x0, x1, y0, y1, p0, p1 = (a[keep] for a in (grp, slot, x0, x1, y0, y1, p0, p1))
        if grp.size == 0:
            break
        examined += grp.size
        # the cheap first-order bound first; the second-order one only where that one
        # cannot drop the box (below)
        ub = _box_bound_first(s, lam, x0, x1, y0, y1, p0, p1, slot)
        # feasible values: the box centre moved into the set, at the middle power and at
        # the lowest (where [R]^+ - λP >= -λ p0)
        piv = None if g_pivot is None else tuple(a[grp] for a in g_pivot)
        cx, cy, ok = _feasible_point(s, slot, 0.5 * (x0 + x1), 0.5 * (y0 + y1), piv)
        empty[grp[ok]] = False
        pc = 0.5 * (p0 + p1)
        at_mid = s.rate(cx, cy, pc, slot) - lam * pc
        use_mid = at_mid >= -lam * p0
        val = np.where(use_mid, at_mid, -lam * p0)
        # and at P = 0, where the value is exactly 0: a group with a feasible point is worth
        # at least 0 (else a group whose maximum is 0, a pivot cell's part of S_n where no
        # rate is positive, compares its boxes' bounds of 1e-11 with a negative value
        # found at P > 0 and never closes: 10 million boxes at T = 42 s, L = 100)
        off = val < 0.0
        val = np.where(ok, np.where(off, 0.0, val), -np.inf)
        p_val = np.where(off, 0.0, np.where(use_mid, pc, p0))
        order = np.lexsort((val, grp))
        last = np.r_[grp[order][1:] != grp[order][:-1], True]
        best_idx = order[last]
        better = val[best_idx] > lower[grp[best_idx]]
        gi, bi = grp[best_idx][better], best_idx[better]
        lower[gi], arg_p[gi], arg_x[gi], arg_y[gi] = val[bi], p_val[bi], cx[bi], cy[bi]
        # no feasible point yet: compare with the floor 0 (P = 0) instead of -inf
        ref = np.where(np.isfinite(lower[grp]), lower[grp], 0.0)
        close = ref + atol + rtol * np.abs(ref)
        need = ~(ub <= close)
        if np.any(need):
            ub[need] = np.minimum(ub[need], _box_bound_second(s, lam, x0[need], x1[need], y0[need], y1[need],
                                                              p0[need], p1[need], slot[need]))
        done = ub <= close
        if np.any(done):
            np.maximum.at(upper, grp[done], ub[done])
        live = ~done
        grp, x0, x1, y0, y1, p0, p1 = (a[live] for a in (grp, x0, x1, y0, y1, p0, p1))
        ub = ub[live]
        if max_per_group is not None and grp.size:
            spent += np.bincount(grp, minlength=g_slot.size)
            over = spent[grp] > max_per_group
            if np.any(over):
                closed = False
                np.maximum.at(upper, grp[over], ub[over])
                grp, x0, x1, y0, y1, p0, p1, ub = (a[~over] for a in (grp, x0, x1, y0, y1, p0, p1, ub))
        if grp.size == 0:
            break
        if 2 * grp.size > max_boxes or (deadline is not None and time.perf_counter() > deadline):
            closed = False
            np.maximum.at(upper, grp, ub)
            grp = grp[:0]
            break
        x0, x1, y0, y1, p0, p1 = _bisect(s, lam, g_slot[grp], x0, x1, y0, y1, p0, p1,
                                         bound=_box_bound_first if split_by_first else _box_bound)
        grp = np.r_[grp, grp]
    else:
        if grp.size:
            closed = False
            np.maximum.at(upper, grp, _box_bound(s, lam, x0, x1, y0, y1, p0, p1, g_slot[grp]))
    # a group whose set is not certified empty is worth at least 0 (P = 0)
    upper = np.where(empty & ~np.isfinite(upper), upper, np.maximum(upper, 0.0))
    upper = np.maximum(upper, lower)
    return {"upper": upper, "lower": lower, "arg_p": arg_p, "arg_x": arg_x, "arg_y": arg_y,
            "boxes": examined, "closed": closed}


def _bisect(s: _Slots, lam: float, slot, x0, x1, y0, y1, p0, p1, bound=_box_bound):
    """Each box bisected along the variable that loosens its bound most: P when the
    bound with only P's width left exceeds the one with only q's, else q's wider axis.
    Returns the children's (x0, x1, y0, y1, p0, p1), first halves then second halves.

    Both bounds are the smaller of the two kinds (:func:`_box_bound`): asking the
    second-order one alone splits large boxes where it is the looser one along the wrong
    variable (a random geometry, T = 61 s, L = 1000: the chain's new cells took 5400
    boxes each instead of a few hundred).

    ``bound``: the bound that decides instead (any choice keeps every bound valid). The
    chain's cells use the first-order one, which costs about a third of the two: on the
    paper's six turning cases (T = 40 and 42 s), the chain alone to 0.1 % took 48 s in
    all against 57 s, to the same bounds."""
    xm, ym, pm = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (p0 + p1)
    both = bound(s, lam, np.r_[xm, x0], np.r_[xm, x1], np.r_[ym, y0], np.r_[ym, y1],
                 np.r_[p0, pm], np.r_[p1, pm], np.r_[slot, slot])
    u_p, u_q = both[:np.size(x0)], both[np.size(x0):]
    split_p = u_p > u_q
    split_x = ~split_p & (x1 - x0 >= y1 - y0)
    split_y = ~split_p & ~split_x
    return (np.r_[x0, np.where(split_x, xm, x0)], np.r_[np.where(split_x, xm, x1), x1],
            np.r_[y0, np.where(split_y, ym, y0)], np.r_[np.where(split_y, ym, y1), y1],
            np.r_[p0, np.where(split_p, pm, p0)], np.r_[np.where(split_p, pm, p1), p1])


def _slot_duals(s: _Slots, lam: float, **limits):
    """g_n(λ) of step 2 for every slot: one group per slot, P ∈ [0, P_max]."""
    return _branch_and_bound(s, lam, np.arange(s.N), **limits)


def _dual_value(s: _Slots, lam: float, slot_upper: np.ndarray, eps_bob: float) -> float:
    """(1 - eps_b) [λ P_bar + mean_n max(0, g_n)] with outward rounding (step 2)."""
    g = np.maximum(slot_upper, 0.0)
    total = lam * s.p_avg + float(np.mean(g))
    return (1.0 - eps_bob) * total * (1.0 + _REL) + _REL


def upper_bound(
    scenario: Scenario,
    *,
    rtol: float = 2e-5,
    atol: float = 1e-7,
    lam: float | None = None,
    lam_iters: int = 16,
    max_boxes: int = 4_000_000,
    max_rounds: int = 200,
    feas_tol: float = 1e-6,
    pivot_evals: int = 384,
    time_limit: float | None = None,
) -> Bound:
    """A certified upper bound on the optimal AESR of problem (7) [bits/channel use].

    Parameters
    ----------
    scenario : Scenario
    rtol, atol : float
        Each slot's branch and bound stops when its bound is within
        ``atol + rtol * |best value found|`` [bits/channel use] of that value.
    lam : float, optional
        Certify at this multiplier of (3a) [1/W] only (no search).
    lam_iters : int
        Bisection steps of the λ search, each a branch and bound at tolerance
        ``max(rtol, COARSE_RTOL)``; the final λ is then certified at ``rtol``.
    max_boxes, max_rounds : int
        Limits of one branch and bound; hitting one leaves a valid, looser bound and
        status ``max_iter``.
    feas_tol : float
        The relative constraint tolerance of the designs the bound must cover
        (:func:`nlpsec.model.check_feasible`'s default).
    pivot_evals : int
        Cells the pivot search (:func:`_pivot_search`) evaluates (up to 3 more: cells
        are split in four). It runs when two consecutive slots' relaxed optima are more
        than 1.5 moves apart (short flights that turn before reaching Bob); 0 turns it
        off.
    time_limit : float, optional
        Wall-clock limit [s]. When it is spent, the λ search and the pivot search stop
        and each branch and bound counts its open boxes at their box bounds: the value
        is still a valid (looser) bound, with status ``time_limit``.

    Returns
    -------
    Bound
        ``value`` >= the AESR of every design that passes
        ``check_feasible(scenario, ..., tol=feas_tol)``.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a nlpsec.Scenario, got {type(scenario).__name__}")
    for name, value in (("rtol", rtol), ("atol", atol), ("feas_tol", feas_tol)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    if lam is not None and not (math.isfinite(lam) and lam >= 0):
        raise ValueError(f"lam must be a finite number >= 0 [1/W], got {lam!r}")
    for name, value in (("lam_iters", lam_iters), ("max_boxes", max_boxes), ("max_rounds", max_rounds),
                        ("pivot_evals", pivot_evals)):
        if int(value) != value or value < (0 if name in ("lam_iters", "pivot_evals") else 1):
            raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    if time_limit is not None and (isinstance(time_limit, bool) or not isinstance(time_limit, (int, float))
                                   or not time_limit > 0):
        raise ValueError(f"time_limit must be a number of seconds > 0 or None, got {time_limit!r}")

    t0 = time.perf_counter()
    lam_given = lam
    s = _Slots.of(scenario, feas_tol)
    if _eve_closer_everywhere(s):
        n = scenario.N
        return Bound(
            value=0.0, status="optimal", lam=0.0, slot_values=np.zeros(n), slot_lower=np.zeros(n),
            params=dict(rtol=rtol, atol=atol, feas_tol=feas_tol, lam_given=lam_given, dual_value=0.0,
                        zero_certificate=True),
            boxes=0, wall_time=time.perf_counter() - t0, scenario=scenario,
            message="Eve is at least as close as Bob at every reachable point: no design has a positive rate",
        )
    deadline = None if time_limit is None else t0 + float(time_limit)

    def out_of_time() -> bool:
        return deadline is not None and time.perf_counter() > deadline

    limits = dict(atol=atol, max_boxes=max_boxes, max_rounds=max_rounds, deadline=deadline)
    coarse = max(rtol, COARSE_RTOL)
    evals: dict[tuple[float, float], tuple] = {}

    def certify(l: float, tol: float):
        if (l, tol) not in evals:
            bb = _slot_duals(s, l, rtol=tol, **limits)
            evals[l, tol] = (_dual_value(s, l, bb["upper"], scenario.eps_bob), bb)
        return evals[l, tol]

    if lam is None:
        # bisection on the sign of a subgradient of the convex dual, P_bar - mean P_n(λ),
        # with P_n(λ) the power of each slot's best point; each step is a valid bound
        a, b = 0.0, _lambda_ceiling(s)
        for _ in range(lam_iters):
            if out_of_time():
                break   # every λ tried is a valid bound: stopping early costs tightness only
            mid = 0.5 * (a + b)
            arg_p = certify(mid, coarse)[1]["arg_p"]
            if s.p_avg - float(np.mean(arg_p)) > 0.0:
                b = mid
            else:
                a = mid
        lam = 0.5 * (a + b)
        # the bisection only approaches 0; where no slot gains from any power the
        # minimiser is λ = 0 itself (then the bound is 0 up to the tolerances)
        certify(0.0, coarse)
    certify(lam, rtol)
    finite = [k for k in evals if math.isfinite(evals[k][0])] or list(evals)
    best_lam, best_tol = min(finite, key=lambda k: evals[k][0])
    value, bb = evals[best_lam, best_tol]
    boxes = sum(e[1]["boxes"] for e in evals.values())
    closed = bb["closed"]
    params = dict(rtol=rtol, atol=atol, lam_iters=lam_iters, max_boxes=max_boxes,
                  max_rounds=max_rounds, feas_tol=feas_tol, lam_given=lam_given,
                  coarse_rtol=coarse, lam_tried=sorted({k[0] for k in evals}),
                  pivot_evals=pivot_evals, pivot_rtol=max(rtol, PIVOT_RTOL), dual_value=float(value),
                  time_limit=time_limit)
    if 0.0 < value <= ZERO_TRY and not out_of_time() and _rate_never_positive(s, deadline=deadline):
        # the bound is its rounding margins only: certify that no reachable point has a
        # positive rate at any power, and the bound is exactly 0
        n = scenario.N
        params.update(zero_certificate=True, dual_value=float(value))
        return Bound(
            value=0.0, status="optimal", lam=float(best_lam), slot_values=np.zeros(n), slot_lower=bb["lower"],
            params=params, boxes=int(boxes), wall_time=time.perf_counter() - t0, scenario=scenario,
            message="no reachable point has a positive rate at any power: every design has AESR 0",
        )
    pivot = _pivot_slot(s, bb) if pivot_evals and math.isfinite(value) and not out_of_time() else None
    if pivot is not None:
        pv = _pivot_search(s, best_lam, pivot, scenario.eps_bob, pivot_evals, bb["upper"],
                           PIVOT_WINDOW, rtol=max(rtol, PIVOT_RTOL), **limits)
        closed = closed and not (out_of_time() and pv["evaluated"] < pivot_evals)
        boxes += pv["boxes"]
        closed = closed and pv["closed"]
        params.update(pivot_slot=pivot, pivot_value=pv["value"], pivot_cells=pv["cells"],
                      pivot_evaluated=pv["evaluated"])
        value = min(value, pv["value"])
    if not math.isfinite(value):
        status, message = "solver_error", "a non-finite bound appeared"
        value = math.inf
    elif out_of_time():
        status, message = "time_limit", f"the time limit of {time_limit:g} s was spent; the bound is valid but looser"
    elif not closed:
        status, message = "max_iter", "a branch and bound hit max_boxes or max_rounds; the bound is valid but looser"
    else:
        status = "optimal"
        message = f"{len(evals)} multipliers tried" + (
            f"; pivot slot {pivot}: {params['pivot_evaluated']} cells evaluated" if pivot is not None else "")
    return Bound(
        value=float(value), status=status, lam=float(best_lam), slot_values=bb["upper"],
        slot_lower=bb["lower"], params=params, boxes=int(boxes), wall_time=time.perf_counter() - t0,
        message=message, scenario=scenario,
        slot_points=np.column_stack([bb["arg_x"], bb["arg_y"], bb["arg_p"]]),
    )


def _pivot_slot(s: _Slots, bb: dict) -> int | None:
    """The slot whose best point is farthest from its neighbours' beyond one move, or
    None when every slot's best point is within 1.5 moves of its neighbours' (then the
    slots' relaxed optima nearly form a path and a pivot gains little).
    """
    x, y = bb["arg_x"], bb["arg_y"]
    ok = np.isfinite(x) & np.isfinite(y) & (bb["lower"] > 0)
    gap = np.hypot(np.diff(x), np.diff(y)) - s.step_relaxed
    gap = np.where(ok[1:] & ok[:-1], gap, -np.inf)
    # half a move: incumbents are only near-optimal, so hovering or travelling slots
    # can be a little over one move apart without any real conflict
    if gap.size == 0 or not np.max(gap) > 0.5 * s.step_relaxed:
        return None
    k = int(np.argmax(gap))
    return k + 1 if k + 1 < s.N - 1 else k


def _pivot_values(s: _Slots, lam: float, m: int, cells: np.ndarray, eps_bob: float,
                  plain: np.ndarray, window: int, **limits):
    """The bound of step 2 for each pivot cell (rows of ``cells``: x0, x1, y0, y1 [m]):
    every trajectory with q_m in the cell has q_n within |n - m| moves of the cell.

    Slots more than ``window`` slots from m keep their ``plain`` bound g_n (valid: their
    set only shrinks), which saves most of the work where the pivot constrains little.
    """
    near = np.flatnonzero(np.abs(np.arange(s.N) - m) <= window)
    n, k = near.size, cells.shape[0]
    g_slot = np.tile(near, k)
    cell = np.repeat(np.arange(k), n)
    rho = np.abs(g_slot - m) * s.step_relaxed * (1 + _REL)
    g_pivot = (cells[cell, 0], cells[cell, 1], cells[cell, 2], cells[cell, 3], rho)
    bb = _branch_and_bound(s, lam, g_slot, g_pivot=g_pivot, **limits)
    up = np.tile(plain, (k, 1))
    up[:, near] = np.minimum(bb["upper"].reshape(k, n), plain[near])
    values = np.array([_row_value(s, lam, row, eps_bob) for row in up])
    return values, bb["boxes"], bb["closed"]


def _row_value(s: _Slots, lam: float, row: np.ndarray, eps_bob: float) -> float:
    """The bound of step 2 from one cell's slot bounds: -inf when a slot's set is
    certified empty (no trajectory passes the cell), +inf when any bound is NaN or +inf
    (nothing is certified there, so the cell must count as unbounded, never be dropped)."""
    if np.any(np.isnan(row)) or np.any(row == np.inf):
        return math.inf
    if np.any(row == -np.inf):
        return -math.inf
    return _dual_value(s, lam, row, eps_bob)


def _pivot_search(s: _Slots, lam: float, m: int, eps_bob: float, budget: int,
                  plain: np.ndarray, window: int, **limits) -> dict:
    """Branch on where slot m is: a tighter bound than step 1 for short flights.

    The cells partition S_m's bounding box; for a cell C, every feasible trajectory with
    q_m ∈ C has |q_n - q_m| <= |n - m| v_max dt, so q_n lies within that distance of C.
    Adding that set to every slot's S_n gives a valid bound for the trajectories through
    C, and the largest over the cells bounds them all. Best first: the cell with the
    largest bound is split in four, ``budget`` cells evaluated in all. Cells that miss
    S_m (or make a slot's set empty) hold no trajectory and are dropped.
    """
    x_lo, x_hi, y_lo, y_hi = (float(a[m]) for a in s.bounding_box())
    tx, ty = np.linspace(x_lo, x_hi, 5), np.linspace(y_lo, y_hi, 5)
    cells = np.array([(tx[i], tx[i + 1], ty[j], ty[j + 1]) for i in range(4) for j in range(4)])
    leaves: list[tuple[float, tuple]] = []
    boxes, closed, evaluated = 0, True, 0

    def add(batch):
        nonlocal boxes, closed, evaluated
        batch = np.asarray(batch, dtype=float)
        slot_m = np.full(batch.shape[0], m)
        batch = batch[~_misses_discs(s, slot_m, *batch.T)]
        if batch.size == 0:
            return
        values, b, c = _pivot_values(s, lam, m, batch, eps_bob, plain, window, **limits)
        boxes += b
        closed = closed and c
        evaluated += batch.shape[0]
        for v, cell in zip(values, batch):
            if v > -np.inf:
                heapq.heappush(leaves, (-v, tuple(cell)))

    add(cells)
    deadline = limits.get("deadline")
    while leaves and evaluated < budget and not (deadline is not None and time.perf_counter() > deadline):
        # the PIVOT_BATCH largest leaves at once: one branch and bound for all their
        # children (a call has a fixed cost of its rounds, whatever its size)
        kids = []
        for _ in range(min(PIVOT_BATCH, len(leaves), max(1, (budget - evaluated) // 4))):
            _, (x0, x1, y0, y1) = heapq.heappop(leaves)
            xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            kids += [(x0, xm, y0, ym), (xm, x1, y0, ym), (x0, xm, ym, y1), (xm, x1, ym, y1)]
        add(kids)
    value = -leaves[0][0] if leaves else -np.inf
    return {"value": float(value), "boxes": boxes, "closed": closed, "evaluated": evaluated,
            "cells": len(leaves)}


def _eve_closer_everywhere(s: _Slots) -> bool:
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


def _rate_never_positive(s: _Slots, max_examined: int = 400_000, deadline: float | None = None) -> bool:
    """True when R(q, P) <= 0 is certified for every slot, every q of its (widened)
    reachable set and every 0 <= P <= P_max (then every feasible design has AESR 0
    exactly); False when it is not (a point with R > 0, or the budget spent).

    Branch and bound over boxes of (x, y, P) at λ = 0. A box is done when its bound
    (:func:`_box_bound`, margins included) is < 0, or, for a box [.] x [0, P1], when

        (a_hi - b_lo)^+ sqrt(P1) / ln 2 < c_b min_{a = a_lo, a_hi} sqrt(2a) / (1 + a P1)   (rounded outward):

    with log2((1+aP)/(1+bP)) <= (a-b)^+ P / ln 2 and sqrtV(γ) >= sqrt(2γ)/(1+γ), every
    P in (0, P1] has R <= sqrt(P) [(a_hi - b_lo)^+ sqrt(P1)/ln 2 - c_b sqrt(2a)/(1 + a P1)]
    < 0 (sqrt(2a)/(1 + a P1) rises and then falls in a, so its least value over
    [a_lo, a_hi] is at an end; Eve's dispersion term only subtracts), and R = 0 at P = 0. This is where the
    ordinary bound cannot reach exactly 0: for finite L the rate falls below 0 near
    P = 0 with infinite slope, but every box at P = 0 is worth 0 plus its rounding margin.
    """
    if not s.c_b > 0.0:
        # L = inf: no dispersion term, so no box at P = 0 can pass (its bound is its margin
        # above 0); the rate is <= 0 everywhere only where Eve is closer everywhere, which
        # _eve_closer_everywhere decides exactly
        return False
    slot = np.arange(s.N)
    grp, x0, x1, y0, y1, p0, p1 = _initial_boxes(s, slot)
    slot = slot[grp]
    lo, hi = 1.0 - 1e3 * _REL, 1.0 + 1e3 * _REL
    examined = 0
    while slot.size:
        keep = ~_misses_discs(s, slot, x0, x1, y0, y1)
        slot, x0, x1, y0, y1, p0, p1 = (a[keep] for a in (slot, x0, x1, y0, y1, p0, p1))
        if slot.size == 0:
            break
        examined += slot.size
        cx, cy, ok = _feasible_point(s, slot, 0.5 * (x0 + x1), 0.5 * (y0 + y1))
        if np.any(ok & (s.rate(cx, cy, np.where(ok, p1, 0.0), slot) > 0)):
            return False
        if examined > max_examined or (deadline is not None and time.perf_counter() > deadline):
            return False
        ub = _box_bound(s, 0.0, x0, x1, y0, y1, p0, p1, slot)
        db_lo, db_hi = _dist2_range(x0, x1, y0, y1, _xy(s.bob, slot))
        _, de_hi = _dist2_range(x0, x1, y0, y1, _xy(s.eve, slot))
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
        x0, x1, y0, y1, p0, p1 = _bisect(s, 0.0, slot, x0, x1, y0, y1, p0, p1)
        slot = np.r_[slot, slot]
    return True


def _lambda_ceiling(s: _Slots) -> float:
    """A λ [1/W] at and above which every slot's best is P = 0 (no transmission).

    R(q, P) <= log2(1 + aP) <= aP / ln2 with a <= xi0 / H^2, so R - λP <= 0 for every
    λ >= xi0 / (H^2 ln 2): the dual's minimiser lies in [0, this].
    """
    return s.xi0 / s.h2 / LN2
