"""Backend ``"sca"``: the paper's Algorithm 1, alternating problems (15) and (18) in
CVXPY, solved with Clarabel.

Symbols (solver units: lengths / H around the midpoint of q_start and q_end, power
/ P_max, so ``gamma_i = g p / D_i`` with ``g = xi0 P_max / H^2`` and
``D_i = |q - w_i|^2 + 1``):

=========  ============================================================  ==========
symbol     meaning                                                       eq.
=========  ============================================================  ==========
u_i        slack, u_i >= gamma_i (upper bound on the SNR)                (8c)
z_i        slack, z_i >= sqrt(V(u_i)), z_i >= 0                           (8d), (8e)
l_i        slack, l_i <= D_i (lower bound on the squared distance)        (11)
c_i        Q^-1(eps_i) / (sqrt(L) ln 2), the dispersion factor of (4)     (4)
=========  ============================================================  ==========

Lifecycle: each subproblem is built once per scenario with ``cvxpy.Parameter`` s for
everything that changes between iterations (linearisation points and their
coefficients, the fixed power or trajectory), so it is DPP and CVXPY compiles it once;
each iteration writes the parameters (computed in numpy), solves, and reads the
variables.

Linearisation points: the paper passes the slack values (U, Z) of one subproblem to
the next (Algorithm 1, steps 4 and 5). We do the same, and then raise them, where a
solver tolerance left them a hair short, to the nearest point of the original
constraints (u >= gamma, z >= sqrt(V(u))) at the current design, so every
linearisation point is feasible for (8) as SCA needs.

A slot with zero power stays off: at û = ẑ = 0, (13) reads 0 >= 2 (u - 0), i.e.
u <= 0, so u = 0 and then (8c) forces p = 0 (in (18)) for the rest of Algorithm 1. The
default initial power is therefore P_bar in every slot (strictly positive); an all-zero
initial power is accepted: that start returns the zero design (an init is a start of its
own, :mod:`nlpsec.multistart`, so the paper's start 0 still runs).
"""

from __future__ import annotations

import logging
import time
import warnings

import numpy as np

from .. import multistart
from ..model import LN2, check_feasible, dispersion, sqrt_dispersion
from ..model import aesr as exact_aesr
from ..scaling import ScaledScenario
from ._common import check_init, merge_options
from ..scenario import Scenario
from ..solution import Solution, StartResult

__all__ = ["solve", "run_start", "algorithm1", "SCAProblems"]

log = logging.getLogger(__name__)

_DEFAULTS = {
    "sca_max_iter": 200,  # Algorithm 1 iterations (Clarabel's own: clarabel={"max_iter": ...})
    "tau": 1e-6,
    "clarabel": None,  # extra Clarabel settings, e.g. {"max_iter": 5}
    "verbose": False,
    "rebuild": False,  # rebuild the CVXPY problems every iteration (benchmark only)
}

#: Clarabel's own defaults, written out so a change upstream does not change our numbers
_CLARABEL_DEFAULTS = {"max_iter": 200, "tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8}


class SCAProblems:
    """The two convex subproblems of Algorithm 1 for one scenario, built once.

    ``trajectory_step`` solves (15) and ``power_step`` solves (18); each returns a
    dict with the new design piece, the slacks, the subproblem's own objective (its
    value of (14) or (17), averaged and times 1 - eps) and the CVXPY status.
    """

    def __init__(self, scenario: Scenario, clarabel: dict | None = None, verbose: bool = False):
        import cvxpy as cp

        self.cp = cp
        self.scenario = s = scenario
        N = self.N = s.N
        self.sc = sc = ScaledScenario(s)
        self.w = {"b": sc.bob, "e": sc.eve}
        self.g = sc.gain
        self.c = {"b": sc.c_b, "e": sc.c_e}
        self.finite = sc.finite
        self.settings = {**_CLARABEL_DEFAULTS, **(clarabel or {})}
        self.verbose = verbose
        self.scale = (1.0 - s.eps_bob) / N
        self._build_trajectory()
        self._build_power()

    # ---- units (nlpsec.scaling) -------------------------------------------------
    def _dist2(self, q_scaled: np.ndarray) -> dict:
        return dict(zip("be", self.sc.dist2(q_scaled)))

    # ---- (15) P3: trajectory ----------------------------------------------------
    def _build_trajectory(self) -> None:
        cp, N = self.cp, self.N
        Q = cp.Variable((N, 2), name="q")
        u = {i: cp.Variable(N, nonneg=True, name=f"u_{i}") for i in "be"}
        z = {i: cp.Variable(N, nonneg=True, name=f"z_{i}") for i in "be"}  # (8e)
        l = {i: cp.Variable(N, name=f"l_{i}") for i in "be"}
        par = {
            "rgp": cp.Parameter(N, nonneg=True, name="two_sqrt_g_p"),  # 2 sqrt(g p[n]), p fixed
            "k_b": cp.Parameter(N, nonneg=True, name="k_b"),  # slope of (14) in |q - w_b|^2
            "a_e": cp.Parameter(N, nonneg=True, name="a_e"),  # 1 / ((1 + û_e) ln 2)
            "const": cp.Parameter(name="const"),
        }
        for i in "be":
            par[f"G_{i}"] = cp.Parameter((N, 2), name=f"G_{i}")  # 2 (q̂ - w_i)
            par[f"h_{i}"] = cp.Parameter(N, name=f"h_{i}")  # D̂_i - 2 (q̂ - w_i).q̂
        s = self.scenario
        step = self.sc.step
        cons = [
            cp.norm(Q[1:] - Q[:-1], 2, axis=1) <= step,  # (1a)
            Q[0] == self.sc.to_solver(s.q_start),  # (1b)
            Q[N - 1] == self.sc.to_solver(s.q_end),
        ]
        for i in "be":
            # (11a) u >= g p / l as the rotated cone u l >= g p, u, l >= 0:
            # |(2 sqrt(g p), u - l)| <= u + l
            cons.append(cp.SOC(u[i] + l[i], cp.vstack([par["rgp"], u[i] - l[i]]), axis=0))
            cons.append(l[i] <= par[f"h_{i}"] + cp.sum(cp.multiply(par[f"G_{i}"], Q), axis=1))  # (12)
        # (14): the log1p(gamma_b) of nlpsec.model.rate_bracket_expr bounded below by its
        # tangent in |q - w_b|^2 (log1p(g p / D) is convex in D), -log1p(gamma_e) bounded
        # below through u_e >= gamma_e and the tangent of log1p at û_e
        rate = par["const"] - cp.sum(cp.multiply(par["k_b"], cp.sum(cp.square(Q - self.w["b"]), axis=1)))
        rate = rate - cp.sum(cp.multiply(par["a_e"], u["e"]))
        if self.finite:
            self._add_dispersion(cons, par, u, z)
            rate = rate - self.c["b"] * cp.sum(z["b"]) - self.c["e"] * cp.sum(z["e"])
        problem = cp.Problem(cp.Maximize(self.scale * rate), cons)  # (15), objective (14)
        self.traj = {"problem": problem, "Q": Q, "u": u, "z": z, "par": par}

    def _add_dispersion(self, cons, par, u, z) -> None:
        """(13), the linearised (8d): 2 ẑ z - 2 (1 + û)^-3 u >= V(û) - 2 (1+û)^-3 û + ẑ^2.

        A concave lower bound of z^2 >= V(u) (V of :func:`nlpsec.model.dispersion`,
        eq. (6)) linearised at (û, ẑ); 2 (1 + û)^-3 is V's slope there."""
        cp, N = self.cp, self.N
        for i in "be":
            par[f"zh_{i}"] = cp.Parameter(N, nonneg=True, name=f"zhat2_{i}")  # 2 ẑ
            par[f"bu_{i}"] = cp.Parameter(N, nonneg=True, name=f"b_{i}")  # 2 (1 + û)^-3
            par[f"r_{i}"] = cp.Parameter(N, name=f"r_{i}")
            cons.append(cp.multiply(par[f"zh_{i}"], z[i]) - cp.multiply(par[f"bu_{i}"], u[i]) >= par[f"r_{i}"])

    def _set_dispersion(self, par, u_hat: dict, z_hat: dict) -> None:
        for i in "be":
            b = 2.0 / (1.0 + u_hat[i]) ** 3
            par[f"zh_{i}"].value = 2.0 * z_hat[i]
            par[f"bu_{i}"].value = b
            par[f"r_{i}"].value = dispersion(u_hat[i]) - b * u_hat[i] + z_hat[i] ** 2

    # ---- (18) P5: power -----------------------------------------------------------
    def _build_power(self) -> None:
        cp, N = self.cp, self.N
        p = cp.Variable(N, name="p")
        u = {i: cp.Variable(N, nonneg=True, name=f"u_{i}") for i in "be"}
        z = {i: cp.Variable(N, nonneg=True, name=f"z_{i}") for i in "be"}  # (8e)
        par = {
            "gd_b": cp.Parameter(N, nonneg=True, name="g_over_Db"),  # g / D_b, q fixed
            "gd_e": cp.Parameter(N, nonneg=True, name="g_over_De"),
            "a_e": cp.Parameter(N, nonneg=True, name="a_e"),
            "const": cp.Parameter(name="const"),
        }
        s = self.scenario
        cons = [
            p >= 0, p <= 1,  # (3b)
            cp.sum(p) <= N * s.p_avg / s.p_max,  # (3a)
            u["b"] >= cp.multiply(par["gd_b"], p),  # (8c)
            u["e"] >= cp.multiply(par["gd_e"], p),
        ]
        # (17): log1p(gamma_b) of nlpsec.model.rate_bracket_expr kept exactly (concave in p);
        # -log1p(gamma_e) replaced by its tangent at û_e (an upper bound of log1p)
        rate = cp.sum(cp.log1p(cp.multiply(par["gd_b"], p))) / LN2
        rate = rate + par["const"] - cp.sum(cp.multiply(par["a_e"], u["e"]))
        if self.finite:
            self._add_dispersion(cons, par, u, z)
            rate = rate - self.c["b"] * cp.sum(z["b"]) - self.c["e"] * cp.sum(z["e"])
        problem = cp.Problem(cp.Maximize(self.scale * rate), cons)  # (18), objective (17)
        self.powr = {"problem": problem, "p": p, "u": u, "z": z, "par": par}

    # ---- solving -------------------------------------------------------------------
    def _solve(self, problem) -> tuple[str, str]:
        """Solve; returns (CVXPY status, Clarabel's status text). Never raises for a
        solver failure: CVXPY turns some Clarabel failures into ``SolverError``."""
        cp = self.cp
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": the status says so and is recorded
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                # the SOC and log1p atoms have no C++ canonicalisation: ask for SciPy's
                # directly instead of letting CVXPY warn and fall back
                problem.solve(solver=cp.CLARABEL, verbose=self.verbose,
                              canon_backend=cp.SCIPY_CANON_BACKEND, **self.settings)
        except cp.error.SolverError as exc:
            return "solver_error", str(exc).strip().splitlines()[0]
        except Exception as exc:  # e.g. a numerical failure inside the reductions
            return "solver_error", f"{type(exc).__name__}: {exc}"
        stats = problem.solver_stats
        extra = getattr(stats, "extra_stats", None)
        text = str(getattr(extra, "status", "")) if extra is not None else ""
        return str(problem.status), text

    def trajectory_step(self, q, p, u_hat: dict, z_hat: dict) -> dict:
        """Solve (15) for fixed power ``p`` (units of P_max) around trajectory ``q`` [m]."""
        t = self.traj
        par = t["par"]
        qs = self.sc.to_solver(q)
        D = self._dist2(qs)
        gp = self.g * np.asarray(p, dtype=float)
        par["rgp"].value = 2.0 * np.sqrt(gp)
        k_b = gp / (D["b"] * (D["b"] + gp) * LN2)
        par["k_b"].value = k_b
        a_e = 1.0 / ((1.0 + u_hat["e"]) * LN2)
        par["a_e"].value = a_e
        for i in "be":
            G = 2.0 * (qs - self.w[i])
            par[f"G_{i}"].value = G
            par[f"h_{i}"].value = D[i] - np.sum(G * qs, axis=1)
        # constants of (14), so the subproblem's value is (14) itself: the objective
        # carries -k_b |q - w_b|^2, and -k_b (D_b - D̂_b) = -k_b |q - w_b|^2 + k_b (D̂_b - 1)
        par["const"].value = (np.log1p(gp / D["b"]) / LN2 + k_b * (D["b"] - 1.0)).sum() \
            - (np.log1p(u_hat["e"]) / LN2 - a_e * u_hat["e"]).sum()
        if self.finite:
            self._set_dispersion(par, u_hat, z_hat)
        status, msg = self._solve(t["problem"])
        out = {"status": status, "message": msg, "objective": t["problem"].value}
        if t["Q"].value is not None:
            out["q"] = self.sc.from_solver(t["Q"].value)
            out["u"] = {i: np.maximum(t["u"][i].value, 0.0) for i in "be"}
            out["z"] = {i: np.maximum(t["z"][i].value, 0.0) if self.finite else np.zeros(self.N) for i in "be"}
        return out

    def power_step(self, q, u_hat: dict, z_hat: dict) -> dict:
        """Solve (18) for the fixed trajectory ``q`` [m]; power in units of P_max."""
        t = self.powr
        par = t["par"]
        D = self._dist2(self.sc.to_solver(q))
        par["gd_b"].value = self.g / D["b"]
        par["gd_e"].value = self.g / D["e"]
        a_e = 1.0 / ((1.0 + u_hat["e"]) * LN2)
        par["a_e"].value = a_e
        par["const"].value = -(np.log1p(u_hat["e"]) / LN2 - a_e * u_hat["e"]).sum()
        if self.finite:
            self._set_dispersion(par, u_hat, z_hat)
        status, msg = self._solve(t["problem"])
        out = {"status": status, "message": msg, "objective": t["problem"].value}
        if t["p"].value is not None:
            out["p"] = np.clip(t["p"].value, 0.0, 1.0)
            out["u"] = {i: np.maximum(t["u"][i].value, 0.0) for i in "be"}
            out["z"] = {i: np.maximum(t["z"][i].value, 0.0) if self.finite else np.zeros(self.N) for i in "be"}
        return out

    def tight_slacks(self, q, p, u=None, z=None) -> tuple[dict, dict]:
        """Slacks raised to feasibility of (8c), (8d) at design (q [m], p / P_max)."""
        D = self._dist2(self.sc.to_solver(q))
        gam = {i: self.g * np.asarray(p) / D[i] for i in "be"}
        u = {i: gam[i] if u is None else np.maximum(u[i], gam[i]) for i in "be"}
        root = {i: sqrt_dispersion(u[i]) for i in "be"}
        z = {i: root[i] if z is None else np.maximum(z[i], root[i]) for i in "be"}
        return u, z

    def is_dpp(self) -> bool:
        return self.traj["problem"].is_dpp() and self.powr["problem"].is_dpp()


# ----------------------------------------------------------------------------------
# Algorithm 1
# ----------------------------------------------------------------------------------
_CVXPY_OK = {"optimal": "optimal", "optimal_inaccurate": "inaccurate"}


def _fail_status(cvxpy_status: str) -> str:
    return "max_iter" if cvxpy_status == "user_limit" else "solver_error"


def _step_failure(scenario: Scenario, res: dict, label: str, q, p) -> tuple[str, str] | None:
    """(status, message) ending Algorithm 1 when a subproblem did not solve or its point
    (q [m], p = P / P_max) fails :func:`check_feasible`; None when the step is usable."""
    if res["status"] not in _CVXPY_OK or q is None or p is None:
        return _fail_status(res["status"]), f"{label}: {res['status']} {res['message']}".strip()
    if not check_feasible(scenario, q, p * scenario.p_max).ok:
        return "inaccurate", f"{label} returned an infeasible point"
    return None


def algorithm1(scenario: Scenario, q0, P0, *, fixed_trajectory: bool = False, max_iter: int = 200,
               tau: float = 1e-6, clarabel: dict | None = None, verbose: bool = False,
               rebuild: bool = False) -> dict:
    """Algorithm 1 of the paper from (q0 [m], P0 [W]).

    Each iteration solves (15) (skipped when ``fixed_trajectory``, the POFT scheme)
    and then (18); stops when the fractional increase of the exact AESR is below
    ``tau``, at ``max_iter`` iterations, or when a subproblem does not return an
    optimal (or optimal_inaccurate) point. Only designs that pass
    :func:`nlpsec.model.check_feasible` are accepted as iterates, so the returned
    design is always the last feasible one. ``rebuild=True`` rebuilds the CVXPY problems
    every iteration (the naive loop, for the benchmark).
    """
    t0 = time.perf_counter()
    probs = SCAProblems(scenario, clarabel, verbose)
    setup = time.perf_counter() - t0
    q = np.array(q0, dtype=float)
    p = np.clip(np.asarray(P0, dtype=float) / scenario.p_max, 0.0, 1.0)
    u, z = probs.tight_slacks(q, p)
    value = exact_aesr(scenario, q, p * scenario.p_max)
    history = [{"iteration": 0, "aesr": value, "trajectory_objective": None, "power_objective": None,
                "trajectory_status": None, "power_status": None, "time": time.perf_counter() - t0}]
    status, message, decreases = "max_iter", f"stopped at max_iter = {max_iter}", []
    for it in range(1, max_iter + 1):
        if rebuild:
            probs = SCAProblems(scenario, clarabel, verbose)
        rec = {"iteration": it, "trajectory_objective": None, "trajectory_status": None,
               "trajectory_time": 0.0}
        q_new = q
        if not fixed_trajectory:
            ts = time.perf_counter()
            res = probs.trajectory_step(q, p, u, z)
            rec.update(trajectory_objective=res["objective"], trajectory_status=res["status"],
                       trajectory_time=time.perf_counter() - ts)
            q_new = res.get("q")
            if q_new is not None:
                q_new[0], q_new[-1] = scenario.q_start, scenario.q_end
            failed = _step_failure(scenario, res, "trajectory subproblem (15)", q_new, p)
            if failed:
                status, message = failed
                break
            u, z = probs.tight_slacks(q_new, p, res["u"], res["z"])  # Algorithm 1, step 4
        ts = time.perf_counter()
        res = probs.power_step(q_new, u, z)
        rec.update(power_objective=res["objective"], power_status=res["status"],
                   power_time=time.perf_counter() - ts)
        p_new = res.get("p")
        failed = _step_failure(scenario, res, "power subproblem (18)", q_new, p_new)
        if failed:
            status, message = failed
            break
        u, z = probs.tight_slacks(q_new, p_new, res["u"], res["z"])
        new_value = exact_aesr(scenario, q_new, p_new * scenario.p_max)
        rec.update(aesr=new_value, time=time.perf_counter() - t0)
        history.append(rec)
        log.debug("Algorithm 1 iteration %d: AESR %.9f", it, new_value)
        if new_value < value - 1e-7 * max(abs(value), 1e-12):
            decreases.append({"iteration": it, "from": value, "to": new_value})
        q, p, old = q_new, p_new, value
        value = new_value
        if abs(value - old) <= tau * max(abs(old), 1e-12):
            status, message = "optimal", f"fractional AESR increase below tau = {tau:g}"
            break
    # optimal_inaccurate subproblems are accepted (their iterates passed the feasibility
    # check) and counted; the run is "inaccurate" only if its last iteration was
    n_inacc = sum(1 for h in history for k in ("trajectory_status", "power_status") if h.get(k) == "optimal_inaccurate")
    last = history[-1]
    if status == "optimal" and "optimal_inaccurate" in (last.get("trajectory_status"), last.get("power_status")):
        status, message = "inaccurate", message + "; the last subproblem was optimal_inaccurate"
    return {"q": q, "P": p * scenario.p_max, "aesr": value, "status": status, "message": message,
            "iterations": len(history) - 1, "history": history, "decreases": decreases,
            "wall_time": time.perf_counter() - t0, "setup_time": setup, "is_dpp": probs.is_dpp(),
            "inaccurate_subproblems": n_inacc}


def run_start(scenario: Scenario, task, fixed: bool, options: dict) -> StartResult:
    """Algorithm 1 from one :class:`nlpsec.multistart.StartTask`."""
    kw = {k: options[k] for k in ("tau", "clarabel", "verbose", "rebuild")}
    res = algorithm1(scenario, task.trajectory, task.power, fixed_trajectory=fixed,
                     max_iter=options["sca_max_iter"], **kw)
    return StartResult(
        index=task.index, seed=task.seed, kind=task.kind, status=res["status"], message=res["message"],
        aesr=res["aesr"], wall_time=res["wall_time"], iterations=res["iterations"], feasible=True,
        setup_time=res["setup_time"], trajectory=res["q"], power=res["P"], history=tuple(res["history"]),
        info={k: res[k] for k in ("decreases", "is_dpp", "inaccurate_subproblems")},
    )


def solve(
    scenario: Scenario,
    scheme_trajectory: np.ndarray | None = None,
    *,
    scheme: str = "jtpo",
    starts: int = 1,
    seed: int = 0,
    workers: int | None = None,
    init=None,
    callback=None,
    **options,
) -> Solution:
    """Algorithm 1 (alternating (15) and (18)) from one or more starts, through
    :func:`nlpsec.multistart.solve`.

    Parameters
    ----------
    scheme_trajectory : array (N, 2) or None
        When given, the trajectory is fixed [m] and only (18) is iterated (POFT).
    scheme : str
        Recorded on the Solution.
    starts : int
        Start 0 is the paper's: the line-segment trajectory with P = P_bar in every
        slot. More starts draw from :func:`nlpsec.starts.initial_guess`.
    init : Solution or (trajectory [m], power [W]), optional
        An extra start (must be feasible), appended. An all-zero power is legitimate:
        every slot then stays off (see the module docstring) and the AESR is 0.
    callback : callable, optional
        See :func:`nlpsec.solve`.
    **options
        ``sca_max_iter`` (Algorithm 1 iterations, default 200), ``tau`` (default 1e-6),
        ``clarabel`` (dict of Clarabel settings, e.g. ``{"max_iter": 5}`` interior-point
        iterations per subproblem), ``verbose``, ``rebuild``.
    """
    opts = merge_options("sca", options, _DEFAULTS, starts)
    if isinstance(opts["sca_max_iter"], bool) or not isinstance(opts["sca_max_iter"], int) or opts["sca_max_iter"] < 1:
        raise ValueError(f"sca_max_iter must be an integer >= 1, got {opts['sca_max_iter']!r}")
    if not opts["tau"] > 0:
        raise ValueError(f"tau must be > 0, got {opts['tau']!r}")
    if opts["clarabel"] is not None and not isinstance(opts["clarabel"], dict):
        raise ValueError(f"clarabel must be a dict of Clarabel settings, got {opts['clarabel']!r}")
    user = check_init(scenario, init)
    return multistart.solve(scenario, "sca", scheme, scheme_trajectory, starts=starts, seed=seed,
                            workers=workers, init=user, callback=callback, options=opts)
