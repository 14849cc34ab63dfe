"""Step 1 of the certified bound: each slot's reachable set, relaxing the mobility
constraints (1a), (1b).

Slot n (1-based) of any feasible trajectory lies in

    S_n = {q : |q - q_I| <= (n-1) v_max dt} ∩ {q : |q - q_F| <= (N-n) v_max dt}

(triangle inequality on the moves). Replacing the trajectory by independent points
q_n ∈ S_n can only raise the maximum. :class:`Slots` holds these discs with the power
range and the coefficients of eq. (4), widened so that the relaxation covers every
design :func:`nlpsec.model.check_feasible` accepts: that check allows each constraint
to be exceeded by ``feas_tol`` of its scale (disc radii, P_max, P_bar grow by it).

Floating point: distances, gains and bounds are rounded outward by the relative margin
:data:`REL`, far above the few ulps numpy's operations lose.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..model import FEAS_TOL, dispersion_coefficients, rate_bracket, snr
from ..scenario import Scenario

__all__ = ["Slots", "REL", "xy", "dist2_range", "box_dist2"]

#: Relative outward-rounding margin on every computed quantity (numpy's elementary
#: functions are accurate to a few ulps, 2.2e-16 each; this is 10^5 times that).
REL = 1e-11


@dataclass(frozen=True)
class Slots:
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
    #: rotated by its θ (:meth:`in_frames`); bob, eve and the discs' centres are then
    #: arrays (N, 2), each row in its slot's frame
    frame: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def of(cls, scenario: Scenario, feas_tol: float = FEAS_TOL) -> "Slots":
        """The relaxation of ``scenario`` that covers every design
        :func:`~nlpsec.model.check_feasible` accepts at tolerance ``feas_tol``."""
        n = scenario.N
        step = scenario.step
        k = np.arange(n, dtype=float)
        # check_feasible allows `feas_tol*step` per move and at each end point.
        grow = (1.0 + feas_tol) * step
        r_i = k * grow + feas_tol * step
        r_f = (n - 1 - k) * grow + feas_tol * step
        c_b, c_e = dispersion_coefficients(scenario)
        discs = ((np.asarray(scenario.q_start, float), r_i * (1 + REL)),
                 (np.asarray(scenario.q_end, float), r_f * (1 + REL)))
        return cls(
            N=n, discs=discs, bob=np.asarray(scenario.bob, float), eve=np.asarray(scenario.eve, float),
            h2=scenario.H**2, xi0=scenario.xi0,
            p_max=scenario.p_max * (1.0 + feas_tol), p_avg=scenario.p_avg * (1.0 + feas_tol),
            c_b=c_b, c_e=c_e, step_relaxed=grow, scenario=scenario,
        )

    def in_frames(self, cos: np.ndarray, sin: np.ndarray) -> "Slots":
        """The same relaxation with each slot's positions in a frame rotated by its angle
        θ_n (``cos``, ``sin``: arrays (N,)): Bob, Eve and the discs' centres become arrays
        (N, 2) of their coordinates in each slot's frame. Distances, and so every bound,
        are those of the original positions; the chain relaxation's cells are boxes in
        these frames (:mod:`nlpsec.relax.chain`)."""
        def local(point):
            x, y = float(point[0]), float(point[1])
            return np.column_stack([cos * x + sin * y, -sin * x + cos * y])

        return dataclasses.replace(self, bob=local(self.bob), eve=local(self.eve),
                                   discs=tuple((local(c), r) for c, r in self.discs), frame=(cos, sin))

    def bounding_box(self) -> tuple[np.ndarray, ...]:
        """(x_lo, x_hi, y_lo, y_hi) [m] per slot: the bounding box of S_n (both discs)."""
        cs = [(xy(c, slice(None)), r) for c, r in self.discs]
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


def xy(point, slot):
    """(x, y) of a point given once (2,), or per slot (N, 2) (frames along the motion,
    :attr:`Slots.frame`), then taken at ``slot``."""
    point = np.asarray(point)
    return (point[0], point[1]) if point.ndim == 1 else (point[slot, 0], point[slot, 1])


def dist2_range(x0, x1, y0, y1, w):
    """Exact [min, max] of |q - w|^2 over the box [x0, x1] x [y0, y1]."""
    dx_lo = np.maximum(np.maximum(x0 - w[0], w[0] - x1), 0.0)
    dy_lo = np.maximum(np.maximum(y0 - w[1], w[1] - y1), 0.0)
    dx_hi = np.maximum(np.abs(x0 - w[0]), np.abs(x1 - w[0]))
    dy_hi = np.maximum(np.abs(y0 - w[1]), np.abs(y1 - w[1]))
    return dx_lo**2 + dy_lo**2, dx_hi**2 + dy_hi**2


def box_dist2(x0, x1, y0, y1, bx0, bx1, by0, by1):
    """Exact squared distance between boxes [x0, x1] x [y0, y1] and [bx0, bx1] x [by0, by1]."""
    dx = np.maximum(np.maximum(bx0 - x1, x0 - bx1), 0.0)
    dy = np.maximum(np.maximum(by0 - y1, y0 - by1), 0.0)
    return dx * dx + dy * dy
