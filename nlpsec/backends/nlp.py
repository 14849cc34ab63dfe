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
H / (v_max dt), 100 at N = 600, where Ipopt then needed 186 iterations instead of 70).
Ipopt then sees numbers of order one (:class:`nlpsec.scaling.ScaledScenario`, shared with
the SCA). One ``nlpsol`` is built per slot count N and Ipopt option set and cached in
each process; everything scenario-specific is the parameter vector ``p`` (named fields
of :class:`NLPParams`), the bounds and the initial guess. The rate is
:func:`nlpsec.model.rate_bracket_expr` itself, evaluated on CasADi symbols.

Multi-start, ``init`` and the choice of the best point are :mod:`nlpsec.multistart`'s;
this module solves one start (:func:`run_start`) and refines (:func:`refine`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, fields, replace

import numpy as np

from .. import multistart
from ..model import check_feasible, rate_bracket_expr, aesr as exact_aesr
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
#: at the start, made N = 600 fail in restoration.
IPOPT_DEFAULTS = {"max_iter": 3000, "tol": 1e-9, "constr_viol_tol": 1e-9, "nlp_scaling_method": "none"}

_DEFAULTS = {"ipopt": None, "polish": 6, "verbose": False, "coarse": 60}

# Ipopt's initial barrier parameter for a start that is already near a solution (the
# resampled coarse solution): the default 0.1 first pushes the point away from it.
_WARM_MU_INIT = 1e-5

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


def _bounds(sc: ScaledScenario, s_ub=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """lbx, ubx, lbg, ubg of the NLP: (1b) as fixed ends, s in [0, min(1, s_ub)], (1a), (3a)."""
    s = sc.scenario
    N = s.N
    lbx = np.concatenate([np.full(2 * N, -np.inf), np.zeros(N)])
    ubx = np.concatenate([np.full(2 * N, np.inf), np.ones(N)])
    if s_ub is not None:
        ubx[2 * N:] = np.minimum(1.0, s_ub)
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


def _build_solver(N: int, settings: IpoptSettings, warm: bool | str = False):
    """Problem (7) for N slots as a CasADi ``nlpsol`` (Ipopt, exact Hessian).

    ``warm`` starts Ipopt's barrier at ``_WARM_MU_INIT`` instead of 0.1; ``warm="duals"``
    also takes the initial multipliers (``lam_x0``, ``lam_g0``, :data:`_DUAL_WARM_OPTIONS`).
    """
    import casadi as ca

    X, Y, S = ca.SX.sym("x", N), ca.SX.sym("y", N), ca.SX.sym("s", N)
    p, par = NLPParams.symbols(ca)
    d2_b = (X - par.bob_x) ** 2 + (Y - par.bob_y) ** 2 + 1.0  # eq. (2), in units of H^2
    d2_e = (X - par.eve_x) ** 2 + (Y - par.eve_y) ** 2 + 1.0
    g_b = par.gain * S**2 / d2_b  # eq. (5)
    g_e = par.gain * S**2 / d2_e
    # sqrt(gamma) = s sqrt(g) / d: smooth at s = 0 (see the module docstring)
    root_b = S * ca.sqrt(par.gain) / ca.sqrt(d2_b)
    root_e = S * ca.sqrt(par.gain) / ca.sqrt(d2_e)
    rate = rate_bracket_expr(g_b, g_e, par.c_b, par.c_e, root_b, root_e, xp=ca)  # eq. (4)
    f = -ca.sum1(rate) / N
    # (1a) as (|dq|^2 / step^2 - 1) * step / H <= 0: its gradient is O(1) for any step
    speed = (((X[1:] - X[:-1]) ** 2 + (Y[1:] - Y[:-1]) ** 2) * par.inv_step2 - 1.0) / ca.sqrt(par.inv_step2)
    avg_power = ca.sum1(S**2) / N  # (3a)
    nlp = {"x": ca.vertcat(X, Y, S), "p": p, "f": f, "g": ca.vertcat(speed, avg_power)}
    opts = {"print_time": False, "ipopt.print_level": 5 if settings.verbose else 0, "ipopt.sb": "yes"}
    opts.update({f"ipopt.{k}": v for k, v in settings.options})
    if warm:
        opts["ipopt.mu_init"] = _WARM_MU_INIT
    if warm == "duals":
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


def _lift(scenario: Scenario, point: StartResult, settings: IpoptSettings, coarse: int) -> StartResult:
    """``point``, a solution on fewer slots, refined onto ``scenario.N`` through
    :func:`_levels`: resampled onto each level and solved there with the warm barrier.
    A failed intermediate level is skipped (the next starts from the last good point);
    the result is that of the solve on N slots, iterations and times of all levels added.
    """
    done = None
    for n in _levels(scenario.N, coarse):
        level = scenario if n == scenario.N else scenario.replace(dt=scenario.T / n)
        r = _ipopt(level, _resample(point.trajectory, n), _resampled_power(scenario, point.power, n),
                   settings, warm=True)
        done = r if done is None else _combined(done, r)
        if n < scenario.N and r.trajectory is not None and r.status in SOLUTION_PRESENT:
            point = r
    return done


def _ipopt_coarse_to_fine(scenario: Scenario, q0, P0, settings: IpoptSettings, coarse: int) -> StartResult:
    """Solve on ``coarse`` slots (dt = T / coarse) from (q0, P0) resampled, then refine the
    solution onto N slots (:func:`_lift`: through 10 x coarse, 100 x coarse, ... slots
    when N is that much larger, each level with a warm-started barrier).

    For large N Ipopt needs fewer iterations this way (measured in bench_nlp.py: at
    N = 6000, 75 iterations of the N-slot problem straight from 60 slots, 34 from 600,
    and a higher AESR). Falls back to a cold solve from (q0, P0) when the coarse
    scenario is infeasible or either solve fails; iterations and time count all levels.
    """
    try:
        small = scenario.replace(dt=scenario.T / coarse)
    except ValueError:  # too few coarse moves to join q_start and q_end
        return _ipopt(scenario, q0, P0, settings)
    c = _ipopt(small, _resample(q0, coarse), _resample(P0, coarse), settings)
    if c.trajectory is None or c.status not in SOLUTION_PRESENT:
        return _combined(c, _ipopt(scenario, q0, P0, settings))
    f = _lift(scenario, c, settings, coarse)
    if f.aesr is None or f.status not in SOLUTION_PRESENT:
        f = _combined(f, _ipopt(scenario, q0, P0, settings))
    return _combined(c, f)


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
                 warm: bool = False, duals=None) -> tuple[StartResult, tuple | None]:
    """:func:`_ipopt`, and the multipliers (lam_x, lam_g) of the returned point (None
    when the solve raised). ``duals``: initial multipliers, e.g. those of the converged
    point (q0, P0) came from; Ipopt then starts from them with the warm barrier
    (:data:`_DUAL_WARM_OPTIONS`).
    """
    sc = ScaledScenario(scenario)
    N = scenario.N
    lbx, ubx, lbg, ubg = _bounds(sc, s_ub)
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
    try:
        solver, setup = _solver(N, settings, "duals" if duals is not None else warm)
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
    """Ipopt from one :class:`nlpsec.multistart.StartTask` (coarse-to-fine for large N).

    A task ``near_solution`` (the user's init) is solved on N slots with the warm barrier
    (``mu_init`` = 1e-5): from the default 0.1, Ipopt first pushes every s = 0 slot into
    the interior and then, maximising the bracket of (4) without [.]^+, can switch every
    slot off (issue 10: a single-slot design worth AESR 0.000715 went to 0; warm, it
    rises to 0.00101).
    """
    settings = IpoptSettings.of(options["ipopt"], options["verbose"])
    coarse = options["coarse"]
    if task.near_solution:
        res = _ipopt(scenario, task.trajectory, task.power, settings, fix_trajectory=fixed, warm=True)
    elif coarse and not fixed and scenario.N > 2 * coarse:
        res = _ipopt_coarse_to_fine(scenario, task.trajectory, task.power, settings, coarse)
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


def _polish_task(task: _PolishTask) -> StartResult:
    """Local search over the set of transmitting slots (:func:`_polish`)."""
    return _polish(task.scenario, task.start, task.fixed, task.settings, task.coarse)


def _active_set_moves(scenario: Scenario, best: StartResult, fixed: bool,
                      settings: IpoptSettings) -> tuple[StartResult, int, int]:
    """The moves of :func:`_polish` on ``scenario``'s own grid: (best point, moves kept,
    Ipopt solves).

    Every re-solve is warm: the first from ``best`` with the warm barrier, the later ones
    from the point and multipliers of the last accepted move (:data:`_DUAL_WARM_OPTIONS`).
    Cold, Ipopt's barrier first pushes the point far from the converged one (at N = 600
    a move cost 75 iterations cold, 31 warm, and the cold solve landed lower).

    A move has two solves: with P = 0 forced on the chosen ends, then with the bound
    lifted. The second is skipped when it cannot change the point: the bound
    multipliers of the forced slots (CasADi's ``lam_x``, positive when the upper bound
    s <= 0 holds the slot down) are all <= 0, i.e. the objective does not rise in those
    slots at P = 0 (the dispersion slope; the usual case), so the forced point is a KKT
    point of the problem without the bound too.
    """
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
                back_duals = None
                if lam is not None:
                    back_duals = (lam[0].copy(), lam[1])
                    back_duals[0][forced] = 0.0
                back, back_lam = _ipopt_duals(scenario, off.trajectory, off.power, settings, None, fixed,
                                              warm=True, duals=back_duals)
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


def _polish(scenario: Scenario, best: StartResult, fixed: bool, settings: IpoptSettings,
            coarse: int = 0) -> StartResult:
    """Escape a local optimum by switching off the first and/or last transmitting slot.

    Ipopt keeps the active set it converged to (P = 0 is a KKT point because of the
    dispersion slope). Move: bound P = 0 on the first and last active slot, re-solve,
    lift the bound and re-solve from there; keep the result if it is feasible and
    better; try both ends together, then each end alone; repeat while it improves
    (:func:`_active_set_moves`, every re-solve warm-started).

    With ``coarse`` and N > 2 coarse (the grids on which :func:`run_start` solves coarse
    to fine, trajectory free), the moves are made on ``coarse`` slots: ``best``
    resampled there and solved warm, the moves, then one refinement onto N
    (:func:`_lift`), only if a move was kept (else the active set, which is all a move
    changes, is the coarse image of ``best``'s and the refinement would return to it).
    A move on the coarse grid switches off T / coarse s of flight, which is what
    changes the value: measured at N = 600, the six cold full-N re-solves took 1.3 s
    and kept no move. The result is the better of ``best`` and the refined point.

    The result keeps the start's index, with kind ``"polish:<kind>"`` and the counts in
    ``info``.
    """
    start, t0 = best, time.perf_counter()
    if coarse and not fixed and scenario.N > 2 * coarse:
        try:
            small = scenario.replace(dt=scenario.T / coarse)
        except ValueError:  # too few coarse moves to join q_start and q_end
            small = None
    else:
        small = None
    if small is None:
        best, moves, solves = _active_set_moves(scenario, best, fixed, settings)
    else:
        c = _ipopt(small, _resample(best.trajectory, coarse), _resampled_power(scenario, best.power, coarse),
                   settings, warm=True)
        moves, solves = 0, 1
        if c.converged:
            c, moves, more = _active_set_moves(small, c, fixed, settings)
            solves += more
        if moves:
            f = _lift(scenario, c, settings, coarse)
            solves += len(_levels(scenario.N, coarse))
            if f.converged and f.aesr > best.aesr:
                best = f
    return replace(best, index=start.index, seed=start.seed, kind=f"polish:{start.kind}",
                   wall_time=time.perf_counter() - t0, setup_time=0.0,
                   info={"polish_moves": moves, "polish_solves": solves})


def refine(scenario: Scenario, results, fixed: bool, options: dict, workers) -> tuple[list, dict]:
    """The local search of :func:`_polish` from the best ``options["polish"]`` distinct
    local optima among the converged starts (on the pool); (refined results, counts)."""
    converged = sorted((r for r in results if r.converged), key=lambda r: -r.aesr)
    reps: list[StartResult] = []
    for r in converged:
        if all(abs(r.aesr - x.aesr) > 1e-6 * x.aesr for x in reps):
            reps.append(r)
    reps = reps[: options["polish"]]
    if not reps:
        return [], {}
    settings = IpoptSettings.of(options["ipopt"], options["verbose"])
    tasks = [_PolishTask(scenario, r, fixed, settings, options["coarse"]) for r in reps]
    polished = multistart.run_all(_polish_task, tasks, workers)
    info = {"polish_moves": sum(r.info["polish_moves"] for r in polished),
            "polish_solves": sum(r.info["polish_solves"] for r in polished)}
    return polished, info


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
        default 6; 0 turns it off), ``coarse`` (when N > 2 * coarse, each start is first
        solved on ``coarse`` slots and refined on N, see :func:`_ipopt_coarse_to_fine`,
        and the local search makes its moves on ``coarse`` slots, see :func:`_polish`;
        default 60, 0 turns both off), ``verbose`` (Ipopt prints).
    """
    opts = merge_options("nlp", options, _DEFAULTS, starts)
    for name in ("polish", "coarse"):
        if isinstance(opts[name], bool) or not isinstance(opts[name], int) or opts[name] < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {opts[name]!r}")
    if opts["coarse"] == 1:
        raise ValueError("coarse must be 0 (off) or >= 2 slots, got 1")
    if opts["ipopt"] is not None and not isinstance(opts["ipopt"], dict):
        raise ValueError(f"ipopt must be a dict of Ipopt options, e.g. {{'max_iter': 100}}, got {opts['ipopt']!r}")
    user = check_init(scenario, init)
    return multistart.solve(scenario, "nlp", scheme, scheme_trajectory, starts=starts, seed=seed,
                            workers=workers, init=user, callback=callback, options=opts)
