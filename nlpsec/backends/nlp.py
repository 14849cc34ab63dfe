"""Backend ``"nlp"``: problem (7) (``P1``) posed directly in CasADi, solved by Ipopt
from many starts.

Formulation
-----------
Variables per slot n: x[n], y[n] and s[n] = sqrt(P[n] / P_max) in [0, 1].
Objective: maximise mean_n of the bracket of (4) (the ``[.]^+`` is dropped as the paper
does for (7a): a slot with a negative rate is better off at P = 0, which is feasible).
Constraints: (1a) as squared moves ``|q[n+1] - q[n]|^2 <= (v_max dt)^2``, (1b) as fixed
variables, (3a) ``mean s^2 <= P_bar / P_max``, (3b) as bounds on s.

The dispersion terms: sqrt(V) with V = 1 - (1 + gamma)^-2 from (6) is not
differentiable at P = 0 (its slope in P is infinite). Writing P = P_max s^2 removes the
problem exactly, without a slack or an approximation:

    sqrt(V) = sqrt(gamma (2 + gamma)) / (1 + gamma)
            = s sqrt(g) sqrt(2 + gamma) / (d (1 + gamma)),   gamma = g s^2 / d^2,

which is smooth (analytic) for every s >= 0 and d >= H > 0. The map s -> P is a
bijection of [0, 1] onto [0, P_max], so the optimisers are the same as those of (7).
A slot with s = 0 is a KKT point (the bound on s carries the dispersion slope), which
is why the set of transmitting slots is a discrete choice that Ipopt does not change:
see :func:`_polish` for the local search that does.

Scaling: lengths in units of H (so d^2 >= 1), centred between q_start and q_end;
power in units of P_max; the speed constraint (1a) written as
(|q[n+1] - q[n]|^2 / (v_max dt)^2 - 1) * v_max dt / H <= 0, whose gradient is of order
one for every dt (the plain squared move over (v_max dt)^2 has gradients of order
H / (v_max dt), which grows as dt shrinks and makes Ipopt take many more iterations).
Ipopt then sees numbers of order one (:class:`nlpsec.scaling.ScaledScenario`, shared with
the SCA). One ``nlpsol`` is built per slot count N and Ipopt option set and cached in
each process; everything scenario-specific is the parameter vector ``p`` (named fields
of :class:`NLPParams`), the bounds and the initial guess. The rate is
:func:`nlpsec.model.rate_bracket_expr` itself, evaluated on CasADi symbols; above
``_SX_UP_TO`` slots as one slot's expressions mapped over N (:func:`_mapped_problem`),
so building the solver costs the same at every N.

Fine time steps
---------------
With N > 2 ``coarse`` slots (default 60) and the trajectory free, the starts and the
local search run on ``coarse`` slots (dt = T / coarse): which slots transmit, the
discrete choice that separates the local optima, is decided there, where a solve costs
a fraction of one on N slots. Only the chosen points (the distinct results of the local
search) are refined onto N (:func:`_lift`, through 10 x coarse, 100 x coarse, ... slots),
so a run makes one N-slot solve per chosen point, not one per start. The starts are
reported on N (their coarse point resampled, feasible, valued by the exact model) with
``info["grid_N"]``, the slot count they were solved on; see :func:`run_start`.

Starts and local search
-----------------------
Besides the multi-start's own starts, :func:`refine` adds relaxation-guided starts
(``guided``, default 3): a scan of the slots' reachable sets with the exact model finds
where a positive rate is possible, and designs that fly there and spend the budget on
the slots of best rate (:func:`_guided_designs`) are solved like the others. On weak
links (a positive rate only near one stretch of the path) random starts often converge
to the all-off design, which is a KKT point of (7) for every geometry; these do not.
The local search (:func:`_polish`) switches transmitting slots off at the ends of the
active set and, while the budget has room for another slot at P_max, switches the
neighbouring slots on.

Multi-start, ``init`` and the choice of the best point are :mod:`nlpsec.multistart`'s;
this module solves one start (:func:`run_start`) and refines (:func:`refine`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, fields, replace

import numpy as np

from .. import multistart, trajectories
from ..model import check_feasible, dispersion_coefficients, distances_sq, rate_bracket, rate_bracket_expr
from ..model import aesr as exact_aesr
from ..primal import budget_power, via_point_design
from ..scaling import ScaledScenario
from ._common import check_init, merge_options
from ..scenario import Scenario
from ..solution import SOLUTION_PRESENT, Solution, StartResult

__all__ = ["solve", "run_start", "refine", "NLPParams", "IPOPT_DEFAULTS"]

log = logging.getLogger(__name__)

_IPOPT_STATUS = {
    "Solve_Succeeded": "local_optimum",
    "Solved_To_Acceptable_Level": "inaccurate",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "time_limit",
    "Maximum_WallTime_Exceeded": "time_limit",
    "Infeasible_Problem_Detected": "infeasible",
}

#: Ipopt options of every solve (``ipopt=`` adds to or overrides them). The variables
#: are scaled by hand (module docstring); Ipopt's gradient-based scaling, computed once
#: from the starting point, sent fine grids (N = 600) into restoration and failure.
IPOPT_DEFAULTS = {"max_iter": 3000, "tol": 1e-9, "constr_viol_tol": 1e-9, "nlp_scaling_method": "none"}

_DEFAULTS = {"ipopt": None, "polish": 6, "verbose": False, "coarse": 60, "guided": 3}

# Ipopt's initial barrier parameter for a start that is already near a solution (the
# resampled coarse solution): the default 0.1 first pushes the point away from it.
_WARM_MU_INIT = 1e-5

# The barrier of a refinement level that starts from the previous level's point and
# multipliers (:func:`_lift`): that point is within the discretisation error of the
# solution, and a larger barrier first pushes it back into the interior, which costs
# iterations on the finest and most expensive grid (benchmarks/bench_nlp.py).
_LIFT_MU_INIT = 1e-8

# A point of the coarse grid is refined onto N (:func:`refine`) when its AESR is within
# this fraction of the best coarse point's: the refinement adds about as much to points
# of the same shape (about 2 % on the paper's scenario from 60 to 600 slots), so a point
# further below does not overtake the best, and each refinement is a solve on N slots.
_LIFT_WITHIN = 0.01

# A re-solve of the local search (:func:`_polish`) starts from a converged point and its
# multipliers: Ipopt takes both (``warm_start_init_point``) and pushes them off their
# bounds by almost nothing, with the same small initial barrier as above.
_DUAL_WARM_OPTIONS = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                      "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                      "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9}

_SOLVERS: dict = {}


# ----------------------------------------------------------------------------------
# problem data (numpy only) and the cached CasADi solver
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class IpoptSettings:
    """The Ipopt options of one solver (``options``: sorted (name, value) pairs, so the
    record is hashable and is the solver cache key with N) and whether it prints."""

    options: tuple
    verbose: bool = False

    @classmethod
    def of(cls, ipopt: dict | None = None, verbose: bool = False) -> "IpoptSettings":
        return cls(tuple(sorted({**IPOPT_DEFAULTS, **(ipopt or {})}.items())), bool(verbose))


@dataclass(frozen=True)
class NLPParams:
    """The NLP's parameter vector ``p`` by name (solver units, :mod:`nlpsec.scaling`):
    Bob and Eve, the gain g of (5), the dispersion factors of (4) and 1 / step^2 of (1a)."""

    bob_x: object
    bob_y: object
    eve_x: object
    eve_y: object
    gain: object
    c_b: object
    c_e: object
    inv_step2: object

    @classmethod
    def of(cls, sc: ScaledScenario) -> "NLPParams":
        s = sc.scenario
        return cls(sc.bob[0], sc.bob[1], sc.eve[0], sc.eve[1], sc.gain, sc.c_b, sc.c_e, (sc.unit / s.step) ** 2)

    @classmethod
    def symbols(cls, ca) -> tuple:
        """(the CasADi vector p, NLPParams of its entries)."""
        p = ca.SX.sym("p", len(fields(cls)))
        return p, cls(*(p[i] for i in range(len(fields(cls)))))

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=float)


def _bounds(sc: ScaledScenario, s_ub=None, s_lb=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """lbx, ubx, lbg, ubg of the NLP: (1b) as fixed ends, s in [max(0, s_lb), min(1, s_ub)],
    (1a), (3a)."""
    s = sc.scenario
    N = s.N
    lbx = np.concatenate([np.full(2 * N, -np.inf), np.zeros(N)])
    ubx = np.concatenate([np.full(2 * N, np.inf), np.ones(N)])
    if s_ub is not None:
        ubx[2 * N:] = np.minimum(1.0, s_ub)
    if s_lb is not None:
        lbx[2 * N:] = np.maximum(0.0, s_lb)
    for k, (a, b) in enumerate(zip(sc.q_start, sc.q_end)):
        lbx[k * N] = ubx[k * N] = a
        lbx[k * N + N - 1] = ubx[k * N + N - 1] = b
    lbg = np.full(N, -np.inf)
    ubg = np.concatenate([np.zeros(N - 1), [s.p_avg / s.p_max]])
    return lbx, ubx, lbg, ubg


def _pack(sc: ScaledScenario, q, P) -> np.ndarray:
    z = sc.to_solver(q)
    s = np.sqrt(np.clip(np.asarray(P, dtype=float) / sc.scenario.p_max, 0.0, 1.0))
    return np.concatenate([z[:, 0], z[:, 1], s])


def _unpack(sc: ScaledScenario, x) -> tuple[np.ndarray, np.ndarray]:
    N = sc.scenario.N
    x = np.asarray(x, dtype=float).ravel()
    q = sc.from_solver(np.column_stack([x[:N], x[N:2 * N]]))
    q[0], q[-1] = sc.scenario.q_start, sc.scenario.q_end
    P = sc.scenario.p_max * np.clip(x[2 * N:], 0.0, 1.0) ** 2
    return q, P


#: Up to this N the NLP is one SX graph of all slots (:func:`_sx_problem`): quick to
#: build at these sizes, and the arithmetic every result at the default N = 60 was
#: computed with. Above it, the graph of one slot mapped over N (:func:`_mapped_problem`).
#: Both evaluate the same functions (to rounding: they agree to ~1e-15).
_SX_UP_TO = 120


def _rate_expr(ca, X, Y, S, par: NLPParams):
    """The bracket of (4) at positions (X, Y) and s = S (CasADi SX, one slot or a vector
    of slots), parameters ``par`` (:meth:`NLPParams.symbols`)."""
    d2_b = (X - par.bob_x) ** 2 + (Y - par.bob_y) ** 2 + 1.0  # eq. (2), in units of H^2
    d2_e = (X - par.eve_x) ** 2 + (Y - par.eve_y) ** 2 + 1.0
    g_b = par.gain * S**2 / d2_b  # eq. (5)
    g_e = par.gain * S**2 / d2_e
    # sqrt(gamma) = s sqrt(g) / d: smooth at s = 0 (see the module docstring)
    root_b = S * ca.sqrt(par.gain) / ca.sqrt(d2_b)
    root_e = S * ca.sqrt(par.gain) / ca.sqrt(d2_e)
    return rate_bracket_expr(g_b, g_e, par.c_b, par.c_e, root_b, root_e, xp=ca)  # eq. (4)


def _sx_problem(ca, N: int) -> tuple[dict, dict]:
    """(7) as one SX expression graph of all N slots; CasADi differentiates it
    (gradient, Jacobian, Hessian of the Lagrangian). (nlp dict, extra nlpsol options)."""
    X, Y, S = ca.SX.sym("x", N), ca.SX.sym("y", N), ca.SX.sym("s", N)
    p, par = NLPParams.symbols(ca)
    f = -ca.sum1(_rate_expr(ca, X, Y, S, par)) / N
    # (1a) as (|dq|^2 / step^2 - 1) * step / H <= 0: its gradient is O(1) for any step
    speed = (((X[1:] - X[:-1]) ** 2 + (Y[1:] - Y[:-1]) ** 2) * par.inv_step2 - 1.0) / ca.sqrt(par.inv_step2)
    avg_power = ca.sum1(S**2) / N  # (3a)
    return {"x": ca.vertcat(X, Y, S), "p": p, "f": f, "g": ca.vertcat(speed, avg_power)}, {}


def _slot_functions(ca):
    """One slot's bracket of (4) as CasADi functions of z = (x, y, s) and ``p``
    (:class:`NLPParams`), the expressions of :func:`_sx_problem` for one slot: the rate;
    the rate and its gradient in z; the upper triangle of its Hessian in z as a 6-vector
    (xx, xy, yy, xs, ys, ss)."""
    z = ca.SX.sym("z", 3)
    p, par = NLPParams.symbols(ca)
    rate = _rate_expr(ca, z[0], z[1], z[2], par)
    hess, grad = ca.hessian(rate, z)
    triu = ca.vertcat(hess[0, 0], hess[0, 1], hess[1, 1], hess[0, 2], hess[1, 2], hess[2, 2])
    return (ca.Function("rate", [z, p], [rate]), ca.Function("rate_grad", [z, p], [rate, grad]),
            ca.Function("rate_hess", [z, p], [triu]))


def _sparse(ca, n_rows: int, n_cols: int, rows, cols, values):
    """The MX matrix with entries ``values`` (an MX column, in the order of the index
    arrays ``rows``, ``cols``): one gather into CasADi's column-major order."""
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    order = np.lexsort((rows, cols))
    pattern = ca.Sparsity.triplet(n_rows, n_cols, rows[order].tolist(), cols[order].tolist())
    return ca.MX(pattern, values[order.tolist()])


def _mapped_problem(ca, N: int) -> tuple[dict, dict]:
    """(7) with one slot's SX expressions (:func:`_slot_functions`) mapped over the N
    slots (``Function.map``): the objective, its gradient and the rate's part of the
    Hessian of the Lagrangian. (1a) and (3a), quadratic in the variables, and their
    derivatives are written out as vector expressions whose sparsity is built in numpy,
    and passed to ``nlpsol`` as ``grad_f``, ``jac_g`` and ``hess_lag``. So the
    expression graph, and the time to build it, do not grow with N (the one SX graph of
    :func:`_sx_problem` grows with N, and at N = 6000 took longer to build than to solve).
    (nlp dict, extra nlpsol options)."""
    rate, rate_grad, rate_hess = (f.map(N) for f in _slot_functions(ca))
    x = ca.MX.sym("x", 3 * N)  # X, Y, S
    p = ca.MX.sym("p", len(fields(NLPParams)))
    X, Y, S = x[:N], x[N:2 * N], x[2 * N:]
    Z = ca.horzcat(X, Y, S).T  # one column per slot
    inv_step2 = p[[f.name for f in fields(NLPParams)].index("inv_step2")]
    root = ca.sqrt(inv_step2)
    dX, dY = X[1:] - X[:-1], Y[1:] - Y[:-1]
    g = ca.vertcat(((dX**2 + dY**2) * inv_step2 - 1.0) / root, ca.sumsqr(S) / N)  # (1a), (3a)
    m, n, k = N - 1, np.arange(N), np.arange(N - 1)
    r, grad = rate_grad(Z, p)
    grad_f = ca.Function("grad_f", [x, p], [-ca.sum2(r) / N, -ca.vec(grad.T) / N], ["x", "p"], ["f", "grad_f_x"])
    jac = _sparse(ca, N, 3 * N, [k, k, k, k, np.full(N, m)], [k, k + 1, N + k, N + k + 1, 2 * N + n],
                  ca.vertcat(-2.0 * root * dX, 2.0 * root * dX, -2.0 * root * dY, 2.0 * root * dY, 2.0 * S / N))
    jac_g = ca.Function("jac_g", [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"])
    # Hessian of lam_f f + lam_g' g, upper triangle: each slot's 3 x 3 block of the rate,
    # a move's 2 sqrt(inv_step2) lam on the diagonals of x and y of its two slots and
    # minus that between them, (3a)'s 2 lam / N on the diagonal of s
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", N)
    h = -lam_f / N * rate_hess(Z, p)
    moves = 2.0 * root * (ca.vertcat(0.0, lam_g[:m]) + ca.vertcat(lam_g[:m], 0.0))  # both moves of a slot
    between = -2.0 * root * lam_g[:m]
    hess = _sparse(ca, 3 * N, 3 * N,
                   [n, n, N + n, n, N + n, 2 * N + n, k, N + k],
                   [n, N + n, N + n, 2 * N + n, 2 * N + n, 2 * N + n, k + 1, N + k + 1],
                   ca.vertcat(h[0, :].T + moves, h[1, :].T, h[2, :].T + moves, h[3, :].T, h[4, :].T,
                              h[5, :].T + 2.0 * lam_g[m] / N, between, between))
    hess_lag = ca.Function("hess_lag", [x, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"],
                           ["triu_hess_gamma_x_x"])
    nlp = {"x": x, "p": p, "f": -ca.sum2(rate(Z, p)) / N, "g": g}
    return nlp, {"grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag}


def _build_solver(N: int, settings: IpoptSettings, warm: bool | str = False):
    """Problem (7) for N slots as a CasADi ``nlpsol`` (Ipopt, exact Hessian):
    :func:`_sx_problem` up to ``_SX_UP_TO`` slots, :func:`_mapped_problem` above.

    ``warm`` starts Ipopt's barrier at ``_WARM_MU_INIT`` instead of 0.1; ``warm="duals"``
    also takes the initial multipliers (``lam_x0``, ``lam_g0``, :data:`_DUAL_WARM_OPTIONS`);
    ``warm="lift"`` takes them with the barrier at ``_LIFT_MU_INIT``.
    """
    import casadi as ca

    nlp, opts = (_sx_problem if N <= _SX_UP_TO else _mapped_problem)(ca, N)
    opts.update({"print_time": False, "ipopt.print_level": 5 if settings.verbose else 0, "ipopt.sb": "yes"})
    opts.update({f"ipopt.{k}": v for k, v in settings.options})
    if warm:
        opts["ipopt.mu_init"] = _LIFT_MU_INIT if warm == "lift" else _WARM_MU_INIT
    if warm in ("duals", "lift"):
        opts.update({f"ipopt.{k}": v for k, v in _DUAL_WARM_OPTIONS.items()})
    return ca.nlpsol("p1", "ipopt", nlp, opts)


def _solver(N: int, settings: IpoptSettings, warm: bool | str = False) -> tuple[object, float]:
    """(the cached solver, seconds spent building it now: 0 when it was cached)."""
    key = (N, settings, warm)
    if key in _SOLVERS:
        return _SOLVERS[key], 0.0
    t0 = time.perf_counter()
    _SOLVERS[key] = _build_solver(N, settings, warm)
    return _SOLVERS[key], time.perf_counter() - t0


def _resample(a, n: int) -> np.ndarray:
    """``a`` (per slot, first axis) linearly interpolated onto ``n`` slots, same ends.

    A trajectory resampled onto more slots stays within v_max: each new move is a part
    of the old path covered at the old speed, over (N_old - 1)/(n - 1) old moves of
    T/N_old each, which is less than the new slot T/n.
    """
    a = np.asarray(a, dtype=float)
    tau = np.linspace(0.0, a.shape[0] - 1.0, n)
    i = np.minimum(np.floor(tau).astype(int), a.shape[0] - 2)
    w = (tau - i).reshape((-1,) + (1,) * (a.ndim - 1))
    return a[i] * (1.0 - w) + a[i + 1] * w


def _resampled_duals(lam, n_old: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The multipliers (lam_x, lam_g) of a solution on ``n_old`` slots, resampled onto
    ``n`` slots: the initial multipliers of the next refinement level (:func:`_lift`).

    The objective is a mean over the slots, so the multiplier of s[k]'s bound (which
    balances the objective's slope in s[k]) scales as 1 / N: resampled, times n_old / n.
    The multipliers of (1a) are a function of time of the same size at every N (each
    balances the pull of the objective on the slots of its move, summed along the
    path), and (3a) has one: both are taken as they are. x and y have no bounds but
    the fixed ends, so their multipliers start at 0.
    """
    lam_x, lam_g = (np.asarray(v, dtype=float).ravel() for v in lam)
    s = _resample(lam_x[2 * n_old:], n) * (n_old / n)
    speed = _resample(lam_g[:n_old - 1], n - 1)
    return np.concatenate([np.zeros(2 * n), s]), np.concatenate([speed, lam_g[n_old - 1:]])


def _combined(first: StartResult, then: StartResult) -> StartResult:
    """``then`` with the iterations and times of ``first`` added (two levels of one start)."""
    return replace(then, iterations=then.iterations + first.iterations,
                   wall_time=then.wall_time + first.wall_time, setup_time=then.setup_time + first.setup_time)


def _levels(N: int, coarse: int) -> list[int]:
    """The slot counts a coarse solution is refined through on its way to N: ``coarse``
    times 10, 100, ... while below N / 2, then N (N = 6000, coarse 60: 600, 6000)."""
    out, n = [], 10 * coarse
    while 2 * n < N:
        out.append(n)
        n *= 10
    return [*out, N]


def _resampled_power(scenario: Scenario, P, n: int) -> np.ndarray:
    """``P`` resampled onto ``n`` slots and scaled down (if needed) to meet (3a)."""
    P1 = _resample(P, n)
    return P1 * min(1.0, scenario.p_avg / max(float(np.mean(P1)), 1e-300))


def _coarse_scenario(scenario: Scenario, coarse: int, fixed: bool) -> Scenario | None:
    """``scenario`` on ``coarse`` slots (dt = T / coarse) when the starts and the local
    search run there: ``coarse`` > 0, N > 2 coarse and the trajectory free. None
    otherwise, and when ``coarse`` moves cannot join q_start and q_end."""
    if not coarse or fixed or scenario.N <= 2 * coarse:
        return None
    try:
        return scenario.replace(dt=scenario.T / coarse)
    except ValueError:  # too few coarse moves to join q_start and q_end
        return None


def _grid(r: StartResult, N: int) -> int:
    """The slot count of the grid on which ``r``'s point was solved (``info["grid_N"]``,
    set where that is not the scenario's N)."""
    return int(r.info.get("grid_N", N))


def _onto(scenario: Scenario, r: StartResult) -> StartResult:
    """``r``, a point solved on fewer slots, resampled onto ``scenario``'s N slots and
    valued there by the exact model (feasible by construction: :func:`_resample` keeps
    (1a), :func:`_resampled_power` (3a)); ``info["grid_N"]`` and the message say on
    how many slots it was solved (its status is that solve's)."""
    n = r.trajectory.shape[0]
    q = _resample(r.trajectory, scenario.N)
    P = _resampled_power(scenario, r.power, scenario.N)
    feasible = check_feasible(scenario, q, P).ok
    return replace(r, trajectory=q, power=P, feasible=feasible, aesr=exact_aesr(scenario, q, P) if feasible else None,
                   message=f"{r.message} on {n} slots (dt = {scenario.T / n:g} s), resampled onto {scenario.N}",
                   info={**r.info, "grid_N": n})


def _lift(scenario: Scenario, point: StartResult, settings: IpoptSettings, coarse: int) -> StartResult:
    """``point``, a solution on fewer slots, refined onto ``scenario.N`` through
    :func:`_levels`: resampled onto each level and solved there.

    The first level starts from ``point`` with the warm barrier (``mu_init`` =
    :data:`_WARM_MU_INIT`, Ipopt's own initial multipliers): between the coarse grid and
    ten times as many slots the solution still moves (where the power switches on and
    off, how long the UAV hovers), and this start leaves Ipopt room to move it. Each
    later level starts from the previous level's point and multipliers
    (:func:`_resampled_duals`) with the barrier at :data:`_LIFT_MU_INIT`: that point
    is within the discretisation error of the new optimum, and without its multipliers
    Ipopt's first steps leave it (its default bound multipliers, 1, are far from the
    objective's slopes, of order 1 / N), which costs about twice the iterations on the
    finest, most expensive level. A level that fails from the multipliers is solved
    again with the warm barrier; a failed intermediate level is skipped (the next
    starts from the last good point). The result is that of the solve on N slots,
    iterations and times of all levels added.
    """
    done, duals, n_prev = None, None, point.trajectory.shape[0]
    for n in _levels(scenario.N, coarse):
        level = scenario if n == scenario.N else scenario.replace(dt=scenario.T / n)
        q0, P0 = _resample(point.trajectory, n), _resampled_power(scenario, point.power, n)
        r = lam = None
        if duals is not None:
            r, lam = _ipopt_duals(level, q0, P0, settings, warm="lift", duals=_resampled_duals(duals, n_prev, n))
        if r is None or not r.converged:
            again, lam = _ipopt_duals(level, q0, P0, settings, warm=True)
            r = again if r is None else _combined(r, again)
        done = r if done is None else _combined(done, r)
        if n < scenario.N and r.trajectory is not None and r.status in SOLUTION_PRESENT:
            point, duals, n_prev = r, lam, n
    return done


def _coarse_start(scenario: Scenario, small: Scenario, q0, P0, settings: IpoptSettings) -> StartResult:
    """One start solved on ``small``'s slots from (q0, P0) resampled there, its point
    resampled onto N (:func:`_onto`): a start on N slots costs N-slot Ipopt iterations,
    and only the best points are refined onto N (:func:`refine`). Falls back to a cold
    solve on N slots from (q0, P0) when the coarse solve fails; iterations and time
    count both."""
    c = _ipopt(small, _resample(q0, small.N), _resample(P0, small.N), settings)
    if not c.converged:
        return _combined(c, _ipopt(scenario, q0, P0, settings))
    return _onto(scenario, c)


def _ipopt(scenario: Scenario, q0, P0, settings: IpoptSettings, s_ub=None, fix_trajectory: bool = False,
           warm: bool = False) -> StartResult:
    """One Ipopt solve of (7) from (q0 [m], P0 [W]): the point and the solver's verdict
    (index, seed and kind are the caller's to set).

    ``fix_trajectory`` fixes x, y at ``q0`` through equal bounds (Ipopt treats them as
    parameters), which leaves the power-only problem of the POFT scheme.
    ``s_ub`` caps s = sqrt(P / P_max) per slot. ``warm``: (q0, P0) is near a solution.
    """
    return _ipopt_duals(scenario, q0, P0, settings, s_ub, fix_trajectory, warm)[0]


def _ipopt_duals(scenario: Scenario, q0, P0, settings: IpoptSettings, s_ub=None, fix_trajectory: bool = False,
                 warm: bool | str = False, duals=None, s_lb=None) -> tuple[StartResult, tuple | None]:
    """:func:`_ipopt`, and the multipliers (lam_x, lam_g) of the returned point (None
    when the solve raised). ``duals``: initial multipliers, e.g. those of the converged
    point (q0, P0) came from; Ipopt then starts from them with the warm barrier
    (:data:`_DUAL_WARM_OPTIONS`), or with ``warm="lift"`` from the smaller barrier of
    :func:`_lift`'s later levels.
    """
    sc = ScaledScenario(scenario)
    N = scenario.N
    lbx, ubx, lbg, ubg = _bounds(sc, s_ub, s_lb)

    if fix_trajectory:
        z = sc.to_solver(q0)
        lbx[:N] = ubx[:N] = z[:, 0]
        lbx[N:2 * N] = ubx[N:2 * N] = z[:, 1]
    x0 = np.clip(_pack(sc, q0, P0), lbx, ubx)
    t0 = time.perf_counter()
    verdict = dict(index=-1, seed=0, kind="", aesr=None)
    args = dict(x0=x0, p=NLPParams.of(sc).vector(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    if duals is not None:
        args.update(lam_x0=duals[0], lam_g0=duals[1])
    mode = warm if warm == "lift" else ("duals" if duals is not None else warm)
    try:
        solver, setup = _solver(N, settings, mode)
        out = solver(**args)
        stats = solver.stats()
        text = str(stats.get("return_status", "unknown"))
        q, P = _unpack(sc, np.asarray(out["x"]))
        lam = (np.asarray(out["lam_x"], dtype=float).ravel(), np.asarray(out["lam_g"], dtype=float).ravel())
    except Exception as exc:  # CasADi raises on NaN inputs and internal failures
        return StartResult(status="solver_error", message=str(exc).strip()[:300],
                           wall_time=time.perf_counter() - t0, **verdict), None
    if fix_trajectory:
        q = np.array(q0, dtype=float)
    if check_feasible(scenario, q, P).ok:
        verdict["aesr"] = exact_aesr(scenario, q, P)
    return StartResult(status=_IPOPT_STATUS.get(text, "solver_error"), message=text,
                       iterations=int(stats.get("iter_count", 0)), wall_time=time.perf_counter() - t0,
                       setup_time=setup, feasible=verdict["aesr"] is not None, trajectory=q, power=P,
                       **verdict), lam


# ----------------------------------------------------------------------------------
# one start, and the local search that refines the best ones
# ----------------------------------------------------------------------------------
def run_start(scenario: Scenario, task, fixed: bool, options: dict) -> StartResult:
    """Ipopt from one :class:`nlpsec.multistart.StartTask`.

    With N > 2 ``coarse`` and the trajectory free, the start is solved on ``coarse``
    slots only and its point resampled onto N (:func:`_coarse_start`; ``info["grid_N"]``
    and the message say so): :func:`refine` chooses which points are refined onto N,
    after the local search on the coarse grid.

    A task ``near_solution`` (the user's init) is solved on N slots with the warm barrier
    (``mu_init`` = 1e-5): from the default 0.1, Ipopt first pushes every s = 0 slot into
    the interior and then, maximising the bracket of (4) without [.]^+, can switch every
    slot off, so that a design with one transmitting slot comes back as 0; warm, it
    keeps its slot and rises.

    """
    settings = IpoptSettings.of(options["ipopt"], options["verbose"])
    small = _coarse_scenario(scenario, options["coarse"], fixed)
    if task.near_solution:
        res = _ipopt(scenario, task.trajectory, task.power, settings, fix_trajectory=fixed, warm=True)
    elif small is not None:
        res = _coarse_start(scenario, small, task.trajectory, task.power, settings)
    else:
        res = _ipopt(scenario, task.trajectory, task.power, settings, fix_trajectory=fixed)
    return replace(res, index=task.index, seed=task.seed, kind=task.kind)


@dataclass(frozen=True)
class _PolishTask:
    scenario: Scenario
    start: StartResult
    fixed: bool
    settings: IpoptSettings
    coarse: int = 0
    moves: bool = True


def _polish_task(task: _PolishTask) -> StartResult:
    """Local search over the set of transmitting slots (:func:`_polish`)."""
    return _polish(task.scenario, task.start, task.fixed, task.settings, task.coarse, task.moves)


@dataclass(frozen=True)
class _LiftTask:
    scenario: Scenario
    point: StartResult
    start: StartResult
    settings: IpoptSettings
    coarse: int


def _lift_task(task: _LiftTask) -> StartResult:
    """A local search's coarse point refined onto N (:func:`_lift`): the better of the
    refined point and the start the search began from, with the search's kind and counts."""
    t0 = time.perf_counter()
    f = _lift(task.scenario, task.point, task.settings, task.coarse)
    best = f if f.converged and (task.start.aesr is None or f.aesr > task.start.aesr) else task.start
    info = {k: task.point.info[k] for k in ("polish_moves", "polish_solves")}
    info["polish_solves"] += len(_levels(task.scenario.N, task.coarse))
    return replace(best, index=task.start.index, seed=task.start.seed, kind=task.point.kind,
                   wall_time=task.point.wall_time + time.perf_counter() - t0, setup_time=f.setup_time, info=info)


def _active_set_moves(scenario: Scenario, best: StartResult, fixed: bool,
                      settings: IpoptSettings) -> tuple[StartResult, int, int]:
    """The moves of :func:`_polish` on ``scenario``'s own grid: (best point, moves kept,
    Ipopt solves).

    Every re-solve is warm: the first from ``best`` with the warm barrier, the later ones
    from the point and multipliers of the last accepted move (:data:`_DUAL_WARM_OPTIONS`).
    Cold, Ipopt's barrier first pushes the point far from the converged one: a move
    then costs more than twice the iterations, and lands lower more often.

    A move has two solves: with P = 0 forced on the chosen ends, then with the bound
    lifted. The second is skipped when it cannot change the point: the bound
    multipliers of the forced slots (CasADi's ``lam_x``, positive when the upper bound
    s <= 0 holds the slot down) are all <= 0, i.e. the objective does not rise in those
    slots at P = 0 (the dispersion slope; the usual case), so the forced point is a KKT
    point of the problem without the bound too.

    Where the budget leaves room, the moves that switch slots on (:func:`_grow_moves`)
    follow, and after each kept one the moves above again.
    """
    best, moves, solves = _shrink_moves(scenario, best, fixed, settings)
    while True:
        grown, grow_moves, more = _grow_moves(scenario, best, fixed, settings)
        solves += more
        if not grow_moves:
            return best, moves, solves
        best, shrink_moves, more = _shrink_moves(scenario, grown, fixed, settings)
        moves, solves = moves + grow_moves + shrink_moves, solves + more


def _released(scenario: Scenario, point: StartResult, lam, forced, fixed: bool,
              settings: IpoptSettings) -> tuple[StartResult, tuple | None]:
    """A move's second solve: from its forced ``point`` and multipliers ``lam`` (those of
    the bounds on the ``forced`` variables set to 0), with the bounds lifted."""
    duals = None
    if lam is not None:
        duals = (lam[0].copy(), lam[1])
        duals[0][forced] = 0.0
    return _ipopt_duals(scenario, point.trajectory, point.power, settings, None, fixed, warm=True, duals=duals)


def _shrink_moves(scenario: Scenario, best: StartResult, fixed: bool,

                  settings: IpoptSettings) -> tuple[StartResult, int, int]:
    """The moves of :func:`_active_set_moves` that switch slots off, repeated while one
    improves: (best point, moves kept, Ipopt solves)."""
    N = scenario.N
    moves = solves = 0
    duals = None
    while True:
        active = np.flatnonzero(best.power > 1e-6 * scenario.p_max)
        if active.size < 2:
            break
        improved = False
        for ends in ((active[0], active[-1]), (active[0],), (active[-1],)):
            forced = 2 * N + np.asarray(ends)
            s_ub = np.ones(N)
            s_ub[list(ends)] = 0.0
            off, lam = _ipopt_duals(scenario, best.trajectory, best.power, settings, s_ub, fixed,
                                    warm=True, duals=duals)
            solves += 1
            if off.trajectory is None:
                continue
            cands = [off]
            if lam is None or np.any(lam[0][forced] > 0.0):
                back, back_lam = _released(scenario, off, lam, forced, fixed, settings)
                solves += 1
                cands.append(back)
            cands = [r for r in cands if r.converged]
            if not cands:
                continue
            cand = max(cands, key=lambda r: r.aesr)
            if cand.aesr > best.aesr * (1.0 + 1e-9):
                log.debug("local search: slots %s off, AESR %.6f -> %.6f",
                          [int(e) for e in ends], best.aesr, cand.aesr)
                best = cand
                duals = lam if cand is off else back_lam
                moves += 1
                improved = True
                break
        if not improved:
            break
    return best, moves, solves



def _grow_moves(scenario: Scenario, best: StartResult, fixed: bool,
                settings: IpoptSettings) -> tuple[StartResult, int, int]:
    """The moves of :func:`_active_set_moves` the other way: switch on the slots off
    between the first and the last transmitting one, and, while the budget (3a) has
    room for one more slot at P_max, the slot before the first and/or after the last.
    (best point, moves kept, Ipopt solves.)

    Ipopt does not make these moves either (P = 0 is a KKT point of every slot). Where
    the budget binds, a slot switched on takes power from the others, and the search
    above, which switches slots off, is the one that helps. Where it does not (a weak
    link: every transmitting slot at P_max, the rate positive only along part of the
    path), the optimum transmits in as many slots as the trajectory can keep where the
    rate is positive, and a local optimum that stops one slot short stays there. A slot
    off between transmitting ones is where the trajectory left the region of positive
    rate and came back: switching it on (the budget then taken from the others) can
    bring the path back in.

    A move: from ``best`` with P = P_max on the new slots, solve with P = P_max forced
    there (s >= 1), then with the bound lifted; keep the better if it beats ``best``;
    the slots between first, then both ends together, then each alone; repeat while it
    improves. The second solve is

    skipped when the forced slots' bound multipliers are >= 0 (the objective would rise
    with more power there, so the bound s >= 1 does not hold them).
    """
    N, p_max = scenario.N, scenario.p_max
    moves = solves = 0
    while True:
        on = best.power > 1e-6 * p_max
        active = np.flatnonzero(on)
        if active.size == 0:
            break
        holes = [int(k) for k in range(active[0], active[-1]) if not on[k]]
        candidates = [tuple(holes)] if holes else []
        if N * scenario.p_avg - float(np.sum(best.power)) >= p_max:
            candidates += [(active[0] - 1, active[-1] + 1), (active[0] - 1,), (active[-1] + 1,)]
        improved, tried = False, []
        for ends in candidates:
            ends = sorted({int(k) for k in ends if 0 <= k < N})
            if not ends or ends in tried:
                continue
            tried.append(ends)
            s_lb = np.zeros(N)
            s_lb[ends] = 1.0
            P0 = best.power.copy()
            P0[ends] = p_max
            on, lam = _ipopt_duals(scenario, best.trajectory, P0, settings, None, fixed, warm=True, s_lb=s_lb)
            solves += 1
            cands = [on]
            forced = 2 * N + np.asarray(ends)
            if on.trajectory is not None and (lam is None or np.any(lam[0][forced] < 0.0)):
                cands.append(_released(scenario, on, lam, forced, fixed, settings)[0])
                solves += 1
            cands = [r for r in cands if r.converged]
            if cands and max(r.aesr for r in cands) > best.aesr * (1.0 + 1e-9):
                cand = max(cands, key=lambda r: r.aesr)
                log.debug("local search: slots %s on, AESR %.6f -> %.6f", ends, best.aesr, cand.aesr)
                best, moves, improved = cand, moves + 1, True
                break
        if not improved:
            break
    return best, moves, solves



def _polish(scenario: Scenario, best: StartResult, fixed: bool, settings: IpoptSettings,
            coarse: int = 0, moves_on: bool = True) -> StartResult:
    """Escape a local optimum by switching off the first and/or last transmitting slot
    (and, where the budget has room, switching on the slots beside them).

    Ipopt keeps the active set it converged to (P = 0 is a KKT point because of the
    dispersion slope). Move: bound P = 0 on the first and last active slot, re-solve,
    lift the bound and re-solve from there; keep the result if it is feasible and
    better; try both ends together, then each end alone; repeat while it improves
    (:func:`_active_set_moves`, every re-solve warm-started; the moves that switch
    slots on are :func:`_grow_moves`). ``moves_on=False`` makes

    no move (what is left is the coarse re-solve below: the refinement of a start
    solved on the coarse grid).

    With ``coarse`` and N > 2 coarse (where :func:`run_start` solves on ``coarse``
    slots), the moves are made on ``coarse`` slots: ``best`` resampled there and solved
    warm, then the moves. A move on the coarse grid switches off T / coarse s of flight,
    which is what changes the value; the same move on N slots switches off a sliver
    and re-solves the whole N-slot problem. The result is then the coarse point, with
    ``info["grid_N"]`` = coarse, which :func:`refine` refines onto N (:func:`_lift`);
    or ``best`` itself when it was solved on N and no move was kept (its active set is
    the coarse image of ``best``'s, and the refinement would return to it).

    The result keeps the start's index, with kind ``"polish:<kind>"`` and the counts in
    ``info``.
    """
    start, t0 = best, time.perf_counter()
    small = _coarse_scenario(scenario, coarse, fixed)
    done = dict(index=start.index, seed=start.seed, kind=f"polish:{start.kind}")
    if small is None:
        best, moves, solves = best, 0, 0
        if moves_on:
            best, moves, solves = _active_set_moves(scenario, best, fixed, settings)
        return replace(best, **done, wall_time=time.perf_counter() - t0, setup_time=0.0,
                       info={"polish_moves": moves, "polish_solves": solves})
    n = small.N
    c = _ipopt(small, _resample(best.trajectory, n), _resampled_power(scenario, best.power, n), settings, warm=True)
    moves, solves = 0, 1
    if c.converged and moves_on:
        c, moves, more = _active_set_moves(small, c, fixed, settings)
        solves += more
    counts = {"polish_moves": moves, "polish_solves": solves}
    wall = time.perf_counter() - t0
    if c.converged and (moves or _grid(start, scenario.N) < scenario.N):
        return replace(c, **done, wall_time=wall, setup_time=0.0, info={**counts, "grid_N": n})
    # no move kept on a start solved on N, or the coarse re-solve failed: the start's own
    # point (refined onto N by refine() if it was solved on the coarse grid)
    grid = {"grid_N": start.info["grid_N"]} if "grid_N" in start.info else {}
    return replace(start, **done, wall_time=wall, setup_time=0.0, info={**counts, **grid})


# ----------------------------------------------------------------------------------
# relaxation-guided starts: a scan of the slots' reachable sets
# ----------------------------------------------------------------------------------
#: The scan's powers, as fractions of P_max, and the points per axis of its grid over
#: the region the UAV can reach.
_SCAN_POWERS = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125)
_SCAN_GRID = 48


def _scan_points(scenario: Scenario) -> np.ndarray:
    """Candidate positions [m], (M, 2): a grid over the ellipse |q - q_start| + |q - q_end|
    <= (N - 1) v_max dt that holds every reachable point, each slot's point nearest Bob
    in its reachable set (alternating projections onto the two discs below), and Bob."""
    s, N = scenario, scenario.N
    qs, qe, bob = (np.asarray(v, dtype=float) for v in (s.q_start, s.q_end, s.bob))
    half = 0.5 * float(np.linalg.norm(qe - qs))
    a = 0.5 * (N - 1) * s.step
    e1 = (qe - qs) / (2.0 * half) if half > 0 else np.array([1.0, 0.0])
    e2 = np.array([-e1[1], e1[0]])
    u = np.linspace(-1.0, 1.0, _SCAN_GRID)
    U, V = (m.ravel() for m in np.meshgrid(u, u))
    inside = U**2 + V**2 <= 1.0
    grid = 0.5 * (qs + qe) + a * U[inside, None] * e1 + np.sqrt(max(a * a - half * half, 0.0)) * V[inside, None] * e2
    k = np.arange(N)
    w = np.tile(bob, (N, 1))
    for _ in range(50):
        for centre, radius in ((qs, k * s.step), (qe, (N - 1 - k) * s.step)):
            d = np.linalg.norm(w - centre, axis=1)
            far = d > radius
            w[far] = centre + (w[far] - centre) * (radius[far] / d[far])[:, None]
    return np.vstack([grid, w, bob])


def _reachable_scan(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where a positive rate is possible, and how much: for each slot k, the best
    bracket of (4) over the scan's points inside k's reachable set S_k (the disc of
    radius k v_max dt around q_start intersected with that of radius (N-1-k) v_max dt
    around q_end) and the scan's powers, and the point that reaches it.

    Returns (points (M, 2) [m], their best bracket over the powers (M,), the best
    bracket per slot (N,; -inf where no point of the scan is reachable), the index of
    its point per slot (N,; -1 there)). Exact model, numpy only: a few thousand
    evaluations of (4).
    """
    s, N = scenario, scenario.N
    pts = _scan_points(s)
    d_b2, d_e2 = distances_sq(s, pts)
    c_b, c_e = dispersion_coefficients(s)
    best = np.full(len(pts), -np.inf)
    for f in _SCAN_POWERS:
        P = f * s.p_max
        best = np.maximum(best, rate_bracket(s.xi0 * P / d_b2, s.xi0 * P / d_e2, c_b, c_e))
    # point i lies in S_k for k in [first_i, last_i]
    first = np.ceil(np.linalg.norm(pts - np.asarray(s.q_start), axis=1) / s.step - 1e-9).astype(int)
    last = np.floor(N - 1 - np.linalg.norm(pts - np.asarray(s.q_end), axis=1) / s.step + 1e-9).astype(int)
    slot_rate, slot_point = np.full(N, -np.inf), np.full(N, -1)
    # best first (ties in index order, on every machine): a slot takes the first point that reaches it
    for i in np.argsort(-best, kind="stable"):
        if best[i] <= 0.0:
            break
        lo, hi = max(first[i], 0), min(last[i], N - 1)
        if lo <= hi:
            free = slot_point[lo:hi + 1] < 0
            slot_point[lo:hi + 1][free] = i
            slot_rate[lo:hi + 1][free] = best[i]
    return pts, best, slot_rate, slot_point


def _guided_designs(scenario: Scenario, count: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Up to ``count`` feasible designs (kind, trajectory [m], power [W]) with a positive
    AESR, built from :func:`_reachable_scan`: fly to the reachable point of best rate
    and hover there (:func:`nlpsec.trajectories.fly_hover_fly`), and via-point designs
    through the best point of the best slot and of the middle slot among those with a
    positive rate (:func:`nlpsec.primal.via_point_design`), each with the budget spent
    at P_max on the slots of best positive rate (:func:`nlpsec.primal.budget_power`).
    Empty when no scanned point has a positive rate (then the optimum is 0 or hides
    between the scan's points, which the bound of the global backend settles)."""
    pts, _, slot_rate, slot_point = _reachable_scan(scenario)
    positive = np.flatnonzero(slot_rate > 0.0)
    if count <= 0 or positive.size == 0:
        return []
    top = int(positive[np.argmax(slot_rate[positive])])
    mid = int(positive[positive.size // 2])
    out, seen = [], []
    q = trajectories.fly_hover_fly(scenario, pts[slot_point[top]])
    for kind, design in (("guided:hover", (q, budget_power(scenario, q))),
                         ("guided:via-best-slot", via_point_design(scenario, top, pts[slot_point[top]])),
                         ("guided:via-middle-slot", via_point_design(scenario, mid, pts[slot_point[mid]]))):
        if design is None or len(out) >= count or any(np.array_equal(design[0], q0) for q0 in seen):
            continue
        q, P = design
        if check_feasible(scenario, q, P).ok and exact_aesr(scenario, q, P) > 0.0:
            out.append((kind, q, P))
            seen.append(q)
    return out


@dataclass(frozen=True)
class _GuidedTask:
    scenario: Scenario
    kind: str
    trajectory: np.ndarray
    power: np.ndarray
    fixed: bool
    settings: IpoptSettings


def _guided_task(task: _GuidedTask) -> StartResult:
    """Ipopt from a guided design, with the warm barrier as for a user's init: from the
    default barrier Ipopt pushes the slots at P = 0 into the interior and can switch
    every slot off."""
    r = _ipopt(task.scenario, task.trajectory, task.power, task.settings, fix_trajectory=task.fixed, warm=True)
    return replace(r, kind=task.kind)


def _guided(scenario: Scenario, results, fixed: bool, options: dict, settings: IpoptSettings,
            workers) -> list[StartResult]:
    """The relaxation-guided starts of :func:`refine` (trajectory free only: they are
    trajectories through the reachable sets): the designs of :func:`_guided_designs`,
    on the coarse grid where the starts run there, each solved by Ipopt (on the pool).
    Returns the solved points and the designs themselves (status ``inaccurate``: a
    candidate that no solver point beat), on N slots (:func:`_onto` from the coarse
    grid)."""
    if options["guided"] <= 0 or fixed:
        return []
    small = _coarse_scenario(scenario, options["coarse"], fixed)
    grid = small or scenario
    designs = _guided_designs(grid, options["guided"])
    if not designs:
        return []
    tasks = [_GuidedTask(grid, kind, q, P, fixed, settings) for kind, q, P in designs]
    out = [replace(r, index=-1) for r in multistart.run_all(_guided_task, tasks, workers)]
    if any(r.converged for r in [*results, *out]):
        # as multistart does with the init: the design itself is a candidate, labelled
        # "inaccurate" (a feasible point, not a solver's); only beside a converged point,
        # so that a run in which no solver converged does not report success
        out += [StartResult(index=-1, seed=0, kind=f"{kind}-design", status="inaccurate",
                            message="a relaxation-guided design itself: no solver point was better", aesr=None,
                            wall_time=0.0, trajectory=q, power=P) for kind, q, P in designs]
    # a solve that failed without a point (a solver error) has nothing to resample
    return [_onto(scenario, r) if small is not None and r.trajectory is not None else r for r in out]


def refine(scenario: Scenario, results, fixed: bool, options: dict, workers) -> tuple[list, dict]:
    """More candidates from the starts' results; returns (refined results, counts).

    1. The relaxation-guided starts (:func:`_guided`, ``options["guided"]`` designs).
    2. The local search of :func:`_polish` from the best ``options["polish"]`` distinct
       local optima among the converged starts, and from the best guided point when it
       is none of those (on the pool).
    3. Where the starts and the search ran on the coarse grid, each distinct resulting
       point refined onto N (:func:`_lift`, on the pool): the only N-slot solves of the
       run. With ``polish=0`` the best start alone is refined onto N.
    """
    settings = IpoptSettings.of(options["ipopt"], options["verbose"])
    guided = _guided(scenario, results, fixed, options, settings, workers)
    distinct = lambda r, others: all(abs(r.aesr - x.aesr) > 1e-6 * x.aesr for x in others)  # noqa: E731
    reps: list[StartResult] = []
    for r in sorted((r for r in results if r.converged), key=lambda r: -r.aesr):
        if distinct(r, reps):
            reps.append(r)
    N, coarse = scenario.N, options["coarse"]
    on_coarse = _coarse_scenario(scenario, coarse, fixed) is not None
    reps = reps[: max(options["polish"], 1) if on_coarse else options["polish"]]
    solved = sorted((r for r in guided if r.converged and not r.kind.endswith("-design")), key=lambda r: -r.aesr)
    if solved and options["polish"] > 0 and distinct(solved[0], reps):
        reps.append(solved[0])  # beside the starts' optima, which are searched as without it
    elif solved and on_coarse and (not reps or solved[0].aesr > reps[0].aesr):
        reps = [solved[0]]  # polish=0: the one point refined onto N is the best of all

    info = {"guided": sum(1 for r in guided if r.kind.endswith("-design"))} if options["guided"] and not fixed else {}

    if not reps:
        return guided, info
    tasks = [_PolishTask(scenario, r, fixed, settings, coarse, options["polish"] > 0) for r in reps]
    polished = multistart.run_all(_polish_task, tasks, workers)
    info.update(polish_moves=sum(r.info["polish_moves"] for r in polished),
                polish_solves=sum(r.info["polish_solves"] for r in polished))
    done, lifts = [], []
    coarse_points = sorted(((r, start) for r, start in zip(polished, reps) if _grid(r, N) < N and r.aesr is not None),
                           key=lambda rs: -rs[0].aesr)
    for r, start in zip(polished, reps):
        if _grid(r, N) == N:
            done.append(r)
    for r, start in coarse_points:
        near_best = r.aesr >= (1.0 - _LIFT_WITHIN) * coarse_points[0][0].aesr and coarse_points[0][0].aesr > 0
        if (not lifts or near_best) and all(abs(r.aesr - x.point.aesr) > 1e-6 * x.point.aesr for x in lifts):
            lifts.append(_LiftTask(scenario, r, start, settings, coarse))
    if lifts:
        done += multistart.run_all(_lift_task, lifts, workers)
        info["polish_solves"] += len(lifts) * len(_levels(N, coarse))
        info["lifted"] = len(lifts)
    return done + guided, info


def solve(
    scenario: Scenario,
    scheme_trajectory: np.ndarray | None = None,
    *,
    scheme: str = "jtpo",
    starts: int = 32,
    seed: int = 0,
    workers: int | None = None,
    init=None,
    callback=None,
    **options,
) -> Solution:
    """Multi-start Ipopt on problem (7) through :func:`nlpsec.multistart.solve`.

    Parameters
    ----------
    scenario : Scenario
        The problem (its L may be ``inf``).
    scheme_trajectory : array (N, 2) or None
        When given, the trajectory is fixed to it [m] and only the power is optimised.
    scheme : str
        Recorded on the Solution.
    starts : int
        Number of starts (>= 1); start 0 is the line-segment trajectory with P = P_bar.
    seed : int
        Seeds the random starts; results do not depend on ``workers``.
    workers : int or None
        Worker processes (default: CPU count); 1 runs in this process.
    init : Solution or (trajectory, power), optional
        An extra start (must be feasible), e.g. another backend's solution.
    callback : callable, optional
        See :func:`nlpsec.solve`.
    **options
        ``ipopt`` (dict of Ipopt options over :data:`IPOPT_DEFAULTS`, e.g.
        ``{"max_iter": 100}`` Ipopt iterations per solve), ``polish`` (how many of the
        best distinct local optima get the active-set local search of :func:`_polish`,
        default 6; 0 turns it off), ``coarse`` (when N > 2 * coarse, the starts and the
        local search run on ``coarse`` slots and only the chosen points are refined onto
        N, see the module docstring and :func:`refine`; default 60, 0 turns it off),
        ``guided`` (how many relaxation-guided designs join the starts, see
        :func:`_guided_designs`; default 3, 0 turns them off), ``verbose`` (Ipopt prints).
    """
    opts = merge_options("nlp", options, _DEFAULTS, starts)
    for name in ("polish", "coarse", "guided"):
        if isinstance(opts[name], bool) or not isinstance(opts[name], int) or opts[name] < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {opts[name]!r}")
    if opts["coarse"] == 1:
        raise ValueError("coarse must be 0 (off) or >= 2 slots, got 1")
    if opts["ipopt"] is not None and not isinstance(opts["ipopt"], dict):
        raise ValueError(f"ipopt must be a dict of Ipopt options, e.g. {{'max_iter': 100}}, got {opts['ipopt']!r}")
    user = check_init(scenario, init)
    return multistart.solve(scenario, "nlp", scheme, scheme_trajectory, starts=starts, seed=seed,
                            workers=workers, init=user, callback=callback, options=opts)
