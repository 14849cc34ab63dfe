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
Ipopt then sees numbers of order one. One ``nlpsol`` is built per slot count N (and option set) and
cached in each process; everything scenario-specific is the parameter vector ``p``,
the bounds and the initial guess.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from ..starts import initial_guess
from ..model import check_feasible, dispersion_coefficients, aesr as exact_aesr
from ..parallel import TaskError, run_tasks
from ._common import check_init, merge_options
from ..scenario import Scenario
from ..solution import SOLUTION_PRESENT, Solution, StartRecord, count_local_optima

__all__ = ["solve"]

log = logging.getLogger(__name__)

_IPOPT_STATUS = {
    "Solve_Succeeded": "optimal",
    "Solved_To_Acceptable_Level": "inaccurate",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "max_iter",
    "Maximum_WallTime_Exceeded": "max_iter",
    "Infeasible_Problem_Detected": "infeasible",
}

_DEFAULTS = {"max_iter": 3000, "tol": 1e-9, "polish": 6, "verbose": False, "coarse": 60}

# Ipopt's initial barrier parameter for a start that is already near a solution (the
# resampled coarse solution): the default 0.1 first pushes the point away from it.
_WARM_MU_INIT = 1e-5

_SOLVERS: dict = {}


# ----------------------------------------------------------------------------------
# problem data (numpy only) and the cached CasADi solver
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Scaled:
    """Scenario numbers in solver units: lengths / H around ``centre``, power / P_max."""

    scenario: Scenario

    @property
    def unit(self) -> float:
        return self.scenario.H

    @property
    def centre(self) -> np.ndarray:
        s = self.scenario
        return 0.5 * (np.asarray(s.q_start) + np.asarray(s.q_end))

    def to_solver(self, q: np.ndarray) -> np.ndarray:
        return (np.asarray(q, dtype=float) - self.centre) / self.unit

    def from_solver(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q) * self.unit + self.centre

    def params(self) -> np.ndarray:
        s = self.scenario
        bob = self.to_solver(s.bob)
        eve = self.to_solver(s.eve)
        gain = s.xi0 * s.p_max / s.H**2
        c_b, c_e = dispersion_coefficients(s)
        inv_step2 = (self.unit / s.step) ** 2
        return np.array([bob[0], bob[1], eve[0], eve[1], gain, c_b, c_e, inv_step2])

    def bounds(self, s_ub=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        s = self.scenario
        N = s.N
        qs, qe = self.to_solver(s.q_start), self.to_solver(s.q_end)
        lbx = np.concatenate([np.full(2 * N, -np.inf), np.zeros(N)])
        ubx = np.concatenate([np.full(2 * N, np.inf), np.ones(N)])
        if s_ub is not None:
            ubx[2 * N:] = np.minimum(1.0, s_ub)
        for k, (a, b) in enumerate(zip(qs, qe)):
            lbx[k * N] = ubx[k * N] = a
            lbx[k * N + N - 1] = ubx[k * N + N - 1] = b
        lbg = np.concatenate([np.full(N - 1, -np.inf), [-np.inf]])
        ubg = np.concatenate([np.zeros(N - 1), [s.p_avg / s.p_max]])
        return lbx, ubx, lbg, ubg

    def pack(self, q, P) -> np.ndarray:
        z = self.to_solver(q)
        s = np.sqrt(np.clip(np.asarray(P, dtype=float) / self.scenario.p_max, 0.0, 1.0))
        return np.concatenate([z[:, 0], z[:, 1], s])

    def unpack(self, x) -> tuple[np.ndarray, np.ndarray]:
        N = self.scenario.N
        x = np.asarray(x, dtype=float).ravel()
        q = self.from_solver(np.column_stack([x[:N], x[N:2 * N]]))
        q[0], q[-1] = self.scenario.q_start, self.scenario.q_end
        P = self.scenario.p_max * np.clip(x[2 * N:], 0.0, 1.0) ** 2
        return q, P


def _build_solver(N: int, max_iter: int, tol: float, verbose: bool, warm: bool = False):
    """Problem (7) for N slots as a CasADi ``nlpsol`` (Ipopt, exact Hessian).

    ``warm`` starts Ipopt's barrier at ``_WARM_MU_INIT`` instead of 0.1.
    """
    import casadi as ca

    X, Y, S = ca.SX.sym("x", N), ca.SX.sym("y", N), ca.SX.sym("s", N)
    p = ca.SX.sym("p", 8)
    bx, by, ex, ey, gain, c_b, c_e, inv_step2 = (p[i] for i in range(8))
    d2_b = (X - bx) ** 2 + (Y - by) ** 2 + 1.0  # eq. (2), in units of H^2
    d2_e = (X - ex) ** 2 + (Y - ey) ** 2 + 1.0
    g_b = gain * S**2 / d2_b  # eq. (5)
    g_e = gain * S**2 / d2_e
    # sqrt(V) of eq. (6), smooth at s = 0 (see the module docstring)
    sv_b = S * ca.sqrt(gain) * ca.sqrt(2.0 + g_b) / (ca.sqrt(d2_b) * (1.0 + g_b))
    sv_e = S * ca.sqrt(gain) * ca.sqrt(2.0 + g_e) / (ca.sqrt(d2_e) * (1.0 + g_e))
    rate = (ca.log1p(g_b) - ca.log1p(g_e)) / math.log(2.0) - c_b * sv_b - c_e * sv_e  # eq. (4)
    f = -ca.sum1(rate) / N
    # (1a) as (|dq|^2 / step^2 - 1) * step / H <= 0: its gradient is O(1) for any step
    speed = (((X[1:] - X[:-1]) ** 2 + (Y[1:] - Y[:-1]) ** 2) * inv_step2 - 1.0) / ca.sqrt(inv_step2)
    avg_power = ca.sum1(S**2) / N  # (3a)
    nlp = {"x": ca.vertcat(X, Y, S), "p": p, "f": f, "g": ca.vertcat(speed, avg_power)}
    opts = {
        "print_time": False,
        "ipopt.print_level": 5 if verbose else 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": float(tol),
        "ipopt.constr_viol_tol": 1e-9,
        # the variables are scaled by hand (module docstring); Ipopt's gradient-based
        # scaling, computed once at the start, made N = 600 fail in restoration
        "ipopt.nlp_scaling_method": "none",
    }
    if warm:
        opts["ipopt.mu_init"] = _WARM_MU_INIT
    return ca.nlpsol("p1", "ipopt", nlp, opts)


def _solver(N: int, options: dict, warm: bool = False):
    key = (N, options["max_iter"], options["tol"], options["verbose"], warm)
    if key not in _SOLVERS:
        _SOLVERS[key] = _build_solver(N, options["max_iter"], options["tol"], options["verbose"], warm)
    return _SOLVERS[key]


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


def _ipopt_coarse_to_fine(scenario: Scenario, q0, P0, options: dict, coarse: int) -> dict:
    """Solve on ``coarse`` slots (dt = T / coarse) from (q0, P0) resampled, resample the
    solution onto N slots and finish there with a warm-started barrier.

    For large N Ipopt needs fewer iterations this way (measured in bench_nlp.py). Falls
    back to a cold solve from (q0, P0) when the coarse scenario is infeasible or either
    solve fails; iterations and time count both levels.
    """
    try:
        small = scenario.replace(dt=scenario.T / coarse)
    except ValueError:  # too few coarse moves to join q_start and q_end
        return _ipopt(scenario, q0, P0, options)
    c = _ipopt(small, _resample(q0, coarse), _resample(P0, coarse), options)
    if c["q"] is None or c["status"] not in SOLUTION_PRESENT:
        return _ipopt(scenario, q0, P0, options)
    q1, P1 = _resample(c["q"], scenario.N), _resample(c["P"], scenario.N)
    P1 *= min(1.0, scenario.p_avg / max(float(np.mean(P1)), 1e-300))
    f = _ipopt(scenario, q1, P1, options, warm=True)
    if f["aesr"] is None or f["status"] not in SOLUTION_PRESENT:
        f = _ipopt(scenario, q0, P0, options)
    f["iterations"] += c["iterations"]
    f["wall_time"] += c["wall_time"]
    return f


def _ipopt(scenario: Scenario, q0, P0, options: dict, s_ub=None, fix_trajectory: bool = False,
           warm: bool = False) -> dict:
    """One Ipopt solve of (7) from (q0, P0); returns the point and the solver's verdict.

    ``fix_trajectory`` fixes x, y at ``q0`` through equal bounds (Ipopt treats them as
    parameters), which leaves the power-only problem of the POFT scheme.
    ``s_ub`` caps s = sqrt(P / P_max) per slot. ``warm``: (q0, P0) is near a solution.
    """
    sc = _Scaled(scenario)
    N = scenario.N
    lbx, ubx, lbg, ubg = sc.bounds(s_ub)
    if fix_trajectory:
        z = sc.to_solver(q0)
        lbx[:N] = ubx[:N] = z[:, 0]
        lbx[N:2 * N] = ubx[N:2 * N] = z[:, 1]
    x0 = np.clip(sc.pack(q0, P0), lbx, ubx)
    t0 = time.perf_counter()
    try:
        solver = _solver(N, options, warm)
        out = solver(x0=x0, p=sc.params(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        text = str(stats.get("return_status", "unknown"))
        status = _IPOPT_STATUS.get(text, "solver_error")
        iters = int(stats.get("iter_count", 0))
        q, P = sc.unpack(np.asarray(out["x"]))
    except Exception as exc:  # CasADi raises on NaN inputs and internal failures
        return {"q": None, "P": None, "status": "solver_error", "message": str(exc).strip()[:300],
                "iterations": 0, "wall_time": time.perf_counter() - t0, "aesr": None}
    if fix_trajectory:
        q = np.array(q0, dtype=float)
    value = exact_aesr(scenario, q, P) if check_feasible(scenario, q, P).ok else None
    return {"q": q, "P": P, "status": status, "message": text, "iterations": iters,
            "wall_time": time.perf_counter() - t0, "aesr": value}


# ----------------------------------------------------------------------------------
# multi-start
# ----------------------------------------------------------------------------------
def _start_task(task) -> dict:
    scenario, q0, P0, fixed, options, coarse = task
    if coarse and not fixed and scenario.N > 2 * coarse:
        return _ipopt_coarse_to_fine(scenario, q0, P0, options, coarse)
    return _ipopt(scenario, q0, P0, options, fix_trajectory=fixed)


def _polish_task(task) -> dict:
    """Local search over the set of transmitting slots (:func:`_polish`)."""
    scenario, result, fixed, options = task
    return _polish(scenario, result, fixed, options)


def _polish(scenario: Scenario, best: dict, fixed: bool, options: dict) -> dict:
    """Escape a local optimum by switching off the first and/or last transmitting slot.

    Ipopt keeps the active set it converged to (P = 0 is a KKT point because of the
    dispersion slope). Move: bound P = 0 on the first and last active slot, re-solve,
    lift the bound and re-solve from there; keep the result if it is feasible and
    better; try both ends together, then each end alone; repeat while it improves.
    """
    moves = 0
    solves = 0
    while True:
        active = np.flatnonzero(best["P"] > 1e-6 * scenario.p_max)
        if active.size < 2:
            break
        improved = False
        for ends in ((active[0], active[-1]), (active[0],), (active[-1],)):
            s_ub = np.ones(scenario.N)
            s_ub[list(ends)] = 0.0
            off = _ipopt(scenario, best["q"], best["P"], options, s_ub, fixed)
            solves += 1
            if off["q"] is None:
                continue
            back = _ipopt(scenario, off["q"], off["P"], options, None, fixed)
            solves += 1
            cands = [r for r in (off, back) if r["aesr"] is not None and r["status"] in SOLUTION_PRESENT]
            if not cands:
                continue
            cand = max(cands, key=lambda r: r["aesr"])
            if cand["aesr"] > best["aesr"] * (1.0 + 1e-9):
                best = cand
                moves += 1
                improved = True
                break
        if not improved:
            break
    return dict(best, polish_moves=moves, polish_solves=solves)


def solve(
    scenario: Scenario,
    scheme_trajectory: np.ndarray | None = None,
    *,
    starts: int = 32,
    seed: int = 0,
    workers: int | None = None,
    init=None,
    **options,
) -> Solution:
    """Multi-start Ipopt on problem (7); the best feasible converged start wins.

    Parameters
    ----------
    scenario : Scenario
        The problem (its L may be ``inf``).
    scheme_trajectory : array (N, 2) or None
        When given, the trajectory is fixed to it [m] and only the power is optimised.
    starts : int
        Number of starts (>= 1); start 0 is the line-segment trajectory with P = P_bar.
    seed : int
        Seeds the random starts; results do not depend on ``workers``.
    workers : int or None
        Worker processes (default: CPU count); 1 runs in this process.
    init : Solution or (trajectory, power), optional
        An extra start (must be feasible), e.g. another backend's solution.
    **options
        ``max_iter`` (Ipopt, default 3000), ``tol`` (default 1e-9), ``polish``
        (how many of the best distinct local optima get the active-set local search
        of :func:`_polish`, default 6; 0 turns it off), ``coarse`` (when N > 2 *
        coarse, each start is first solved on ``coarse`` slots and refined on N, see
        :func:`_ipopt_coarse_to_fine`; default 60, 0 turns it off), ``verbose``.
    """
    opts = merge_options("nlp", options, _DEFAULTS, starts)
    for name in ("polish", "coarse"):
        if isinstance(opts[name], bool) or not isinstance(opts[name], int) or opts[name] < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {opts[name]!r}")
    if opts["coarse"] == 1:
        raise ValueError("coarse must be 0 (off) or >= 2 slots, got 1")
    user = check_init(scenario, init)
    t0 = time.perf_counter()
    fixed = scheme_trajectory is not None
    guesses = [initial_guess(scenario, k, seed) for k in range(starts)]
    if fixed:
        guesses = [(kind, np.asarray(scheme_trajectory, dtype=float), P) for kind, _, P in guesses]
    if user is not None:
        guesses.append(("init", user[0] if not fixed else np.asarray(scheme_trajectory), user[1]))
    solver_opts = {k: opts[k] for k in ("max_iter", "tol", "verbose")}
    tasks = [(scenario, q, P, fixed, solver_opts, opts["coarse"]) for _, q, P in guesses]
    results = run_tasks(_start_task, tasks, workers)

    records = []
    for k, ((kind, _, _), res) in enumerate(zip(guesses, results)):
        if isinstance(res, TaskError):
            res = {"q": None, "P": None, "status": "solver_error", "message": res.message,
                   "iterations": 0, "wall_time": 0.0, "aesr": None}
            results[k] = res
        records.append(StartRecord(
            index=k, seed=seed, kind=kind, status=res["status"], message=res["message"],
            aesr=res["aesr"], wall_time=res["wall_time"], iterations=res["iterations"],
            feasible=res["aesr"] is not None,
        ))
    converged = [r for r in results if r["aesr"] is not None and r["status"] in SOLUTION_PRESENT]
    n_opt, hits = count_local_optima([r["aesr"] for r in converged])
    pool = converged or [r for r in results if r["aesr"] is not None]
    info = {"starts_failed": sum(1 for r in results if r["status"] not in SOLUTION_PRESENT)}
    if not pool:
        statuses = sorted({r["status"] for r in results})
        return Solution(
            scenario=scenario, backend="nlp", scheme="", status="solver_error" if "solver_error" in statuses else statuses[0],
            message=f"no start returned a feasible point (start statuses: {statuses})",
            wall_time=time.perf_counter() - t0, starts=records, n_local_optima=0, best_hits=0, info=info,
        )
    # distinct local optima, best first, one representative each
    pool.sort(key=lambda r: -r["aesr"])
    reps = []
    for r in pool:
        if all(abs(r["aesr"] - x["aesr"]) > 1e-6 * x["aesr"] for x in reps):
            reps.append(r)
    best = reps[0]
    if opts["polish"] and converged:
        polished = run_tasks(_polish_task, [(scenario, r, fixed, solver_opts) for r in reps[: opts["polish"]]], workers)
        polished = [r for r in polished if not isinstance(r, TaskError)]
        info["polish_moves"] = sum(r["polish_moves"] for r in polished)
        info["polish_solves"] = sum(r["polish_solves"] for r in polished)
        info["best_before_polish"] = best["aesr"]
        best = max([best, *polished], key=lambda r: r["aesr"])
    return Solution.from_design(
        scenario, best["q"], best["P"], status=best["status"], message=best["message"],
        backend="nlp", scheme="", wall_time=time.perf_counter() - t0,
        iterations=best["iterations"], starts=records, n_local_optima=n_opt, best_hits=hits, info=info,
    )
