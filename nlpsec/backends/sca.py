"""Backend ``"sca"``: the paper's Algorithm 1, alternating problems (15) and (18),
defined in CVXPY and solved with Clarabel.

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

Lifecycle: each subproblem is defined once per scenario as a CVXPY problem with
``cvxpy.Parameter`` s for everything that changes between iterations (linearisation
points and their coefficients, the fixed power or trajectory), so it is DPP; each
iteration computes the parameter values in numpy and solves. By default
(``formulation="clarabel"``) the same two problems are assembled once directly in
Clarabel's form with a fixed sparsity pattern, and each iteration writes the values
into it and updates the Clarabel solver: CVXPY's one DPP compilation costs time and
memory ~ N^2, more than all of Algorithm 1's solves from N of a few hundred on.
``formulation="cvxpy"`` solves through CVXPY; ``tests/test_sca_fast.py`` checks that
both give the same solutions. Clarabel has no warm start: every subproblem is solved
from Clarabel's own initial point. Where the time goes (Clarabel, CVXPY, this module's
numpy) is what ``benchmarks/bench_sca.py`` measures: at fine time steps it is
Clarabel's interior-point iterations, so the forms below are chosen for few of them.

Linearisation points: the paper passes the slack values (U, Z) of one subproblem to
the next (Algorithm 1, steps 4 and 5). We do the same, and then raise them, where a
solver tolerance left them a hair short, to the nearest point of the original
constraints (u >= gamma, z >= sqrt(V(u))) at the current design, so every
linearisation point is feasible for (8) as SCA needs.

A slot with zero power stays off: at û = ẑ = 0, (13) reads 0 >= 2 (u - 0), i.e.
u <= 0, so u = 0 and then (8c) forces p = 0 (in (18)) for the rest of Algorithm 1. The
default initial power is therefore P_bar in every slot (strictly positive); an all-zero
initial power is accepted: that start returns the zero design (an init is a start of its
own, :mod:`nlpsec.multistart`, so the paper's start 0 still runs). For L < inf the
subproblems treat such a slot exactly so, in a form with an interior: a power step's
P below :attr:`SCAProblems.OFF` (an interior-point solution's image of 0) is 0, the
slot's slacks are 0, and (13) is given a z coefficient there that leaves the
subproblems' solutions unchanged (:meth:`SCAProblems._dispersion_values`). Written as
the paper writes it, (13) at û = ẑ = 0 is an equality in disguise; with many slots off,
as at fine time steps, Clarabel then needed two to three times the iterations and
often stopped at its reduced accuracy.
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
from ..scenario import Scenario
from ..solution import Solution, StartResult
from ._common import check_init, merge_options

__all__ = ["solve", "run_start", "algorithm1", "SCAProblems"]

log = logging.getLogger(__name__)

_DEFAULTS = {
    "sca_max_iter": 200,  # Algorithm 1 iterations (Clarabel's own: clarabel={"max_iter": ...})
    "tau": 1e-6,
    "clarabel": None,  # extra Clarabel settings, e.g. {"max_iter": 5}
    "verbose": False,
    "rebuild": False,  # rebuild the subproblems every iteration (benchmark only)
    "formulation": "clarabel",  # "clarabel" (direct, default) or "cvxpy" (the DPP definition)
}

#: Clarabel's own defaults, written out so a change upstream does not change our numbers
_CLARABEL_DEFAULTS = {"max_iter": 200, "tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8}


class SCAProblems:
    """The two convex subproblems of Algorithm 1 for one scenario, built once.

    ``trajectory_step`` solves (15) and ``power_step`` solves (18); each returns a
    dict with the new design piece, the slacks, the subproblem's own objective (its
    value of (14) or (17), averaged and times 1 - eps) and the CVXPY status.

    Each step first computes the subproblem's parameters in numpy (``_trajectory_values``,
    ``_power_values``: linearisation coefficients, the fixed power or trajectory), then
    hands them to one of two solvers of the same problem:

    - ``formulation="cvxpy"``: the CVXPY problems ``traj`` and ``powr`` (DPP, the
      definition of (15) and (18)); CVXPY compiles each once, on its first solve.
    - ``formulation="clarabel"`` (default): the same conic problems written directly in
      Clarabel's form (:class:`_TrajectoryCone`, :class:`_PowerCone`), assembled once
      with a fixed sparsity pattern; each step writes the new values into that pattern
      and updates the Clarabel solver. CVXPY's DPP compilation costs time and memory
      proportional to (number of variables) x (number of parameters), i.e. N^2 (about
      a gigabyte at N = 600, more than the machine has at N = 6000), while this
      assembly is O(N).
      ``tests/test_sca_fast.py`` checks that both give the same solutions.
    """

    FORMULATIONS = ("clarabel", "cvxpy")
    #: For L < inf, a power below this [P_max] after a power step (18) is 0. An
    #: interior-point solver leaves a slot that (18) switches off at P of the order of
    #: its tolerance (1e-8) rather than 0; in exact arithmetic Algorithm 1 keeps such a
    #: slot off (the module docstring), and its bracket of (4) at that P is negative.
    OFF = 1e-7


    def __init__(self, scenario: Scenario, clarabel: dict | None = None, verbose: bool = False,
                 formulation: str = "clarabel"):
        if formulation not in self.FORMULATIONS:
            raise ValueError(f"formulation must be one of {self.FORMULATIONS}, got {formulation!r}")
        self.scenario = s = scenario
        self.N = s.N
        self.sc = sc = ScaledScenario(s)
        self.w = {"b": sc.bob, "e": sc.eve}
        self.g = sc.gain
        self.c = {"b": sc.c_b, "e": sc.c_e}
        self.finite = sc.finite
        self.settings = {**_CLARABEL_DEFAULTS, **(clarabel or {})}
        self.verbose = verbose
        self.scale = (1.0 - s.eps_bob) / s.N
        self.formulation = formulation
        self._cvx = {}
        if formulation == "clarabel":
            self._cone = {"traj": _TrajectoryCone(self), "powr": _PowerCone(self)}
        else:
            self.traj, self.powr  # noqa: B018  (build the CVXPY problems now: setup time)

    # ---- the CVXPY problems, built on first use -------------------------------------
    @property
    def traj(self) -> dict:
        """(15) as a CVXPY problem: ``{"problem", "Q", "u", "z", "par"}``."""
        if "traj" not in self._cvx:
            self._build_trajectory()
        return self._cvx["traj"]

    @property
    def powr(self) -> dict:
        """(18) as a CVXPY problem: ``{"problem", "p", "u", "z", "par"}``."""
        if "powr" not in self._cvx:
            self._build_power()
        return self._cvx["powr"]

    # ---- units (nlpsec.scaling) -------------------------------------------------
    def _dist2(self, q_scaled: np.ndarray) -> dict:
        return dict(zip("be", self.sc.dist2(q_scaled)))

    # ---- (15) P3: trajectory ----------------------------------------------------
    def _build_trajectory(self) -> None:
        import cvxpy as cp

        N = self.N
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
        cons = [
            # (1a) as N - 1 cones (v_max dt / H, q[n+1] - q[n]): a constant cone head,
            # so CVXPY adds no epigraph variable
            cp.SOC(np.full(N - 1, self.sc.step), Q[1:] - Q[:-1], axis=1),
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
        # below through u_e >= gamma_e and the tangent of log1p at û_e. |q - w_b|^2 is
        # written |q|^2 - 2 w_b.q (+ |w_b|^2 in "const"): square() of the variable itself,
        # so CVXPY adds no copy of q - w_b
        rate = par["const"] - cp.sum(cp.multiply(par["k_b"], cp.sum(cp.square(Q), axis=1) - 2.0 * (Q @ self.w["b"])))
        rate = rate - cp.sum(cp.multiply(par["a_e"], u["e"]))
        if self.finite:
            self._add_dispersion(cons, par, u, z)
            rate = rate - self.c["b"] * cp.sum(z["b"]) - self.c["e"] * cp.sum(z["e"])
        problem = cp.Problem(cp.Maximize(self.scale * rate), cons)  # (15), objective (14)
        self._cvx["traj"] = {"problem": problem, "Q": Q, "u": u, "z": z, "par": par}

    def _add_dispersion(self, cons, par, u, z) -> None:
        """(13), the linearised (8d): 2 ẑ z - 2 (1 + û)^-3 u >= V(û) - 2 (1+û)^-3 û + ẑ^2.

        A concave lower bound of z^2 >= V(u) (V of :func:`nlpsec.model.dispersion`,
        eq. (6)) linearised at (û, ẑ); 2 (1 + û)^-3 is V's slope there."""
        import cvxpy as cp

        N = self.N
        for i in "be":
            par[f"zh_{i}"] = cp.Parameter(N, nonneg=True, name=f"zhat2_{i}")  # 2 ẑ
            par[f"bu_{i}"] = cp.Parameter(N, nonneg=True, name=f"b_{i}")  # 2 (1 + û)^-3
            par[f"r_{i}"] = cp.Parameter(N, name=f"r_{i}")
            cons.append(cp.multiply(par[f"zh_{i}"], z[i]) - cp.multiply(par[f"bu_{i}"], u[i]) >= par[f"r_{i}"])

    @staticmethod
    def _off(u_hat: dict) -> np.ndarray:
        """The slots that (13) holds off: linearisation point û_b = û_e = 0 (p = 0; see
        :meth:`tight_slacks`)."""
        return (u_hat["b"] == 0.0) & (u_hat["e"] == 0.0)

    def _dispersion_values(self, u_hat: dict, z_hat: dict) -> dict:
        """The parameters of (13), 2 ẑ z - b u >= r, at (û, ẑ).

        At û = ẑ = 0 (a slot that is off) (13) reads 0 z - 2 u >= 0: with u >= 0 an
        equality in disguise, u = 0, which leaves the interior-point solver no interior
        (it took two to three times the iterations with many slots off). There the z
        coefficient is 1 instead, z - 2 u >= 0: with z's cost c_i > 0 in (14) and (17)
        the optimum is still u = z = 0, so the subproblem's solution and value are the
        same. In (18) (13) is what holds such a slot's power at 0, so :meth:`_power_values`
        also takes the slot's rate away; see there.
        """
        out = {}
        off = self._off(u_hat)
        for i in "be":
            b = 2.0 / (1.0 + u_hat[i]) ** 3
            out[f"zh_{i}"] = np.where(off, 1.0, 2.0 * z_hat[i])
            out[f"bu_{i}"] = b
            out[f"r_{i}"] = dispersion(u_hat[i]) - b * u_hat[i] + z_hat[i] ** 2
        return out

    def _trajectory_values(self, q, p, u_hat: dict, z_hat: dict) -> dict:
        """The parameters of (15) at trajectory ``q`` [m], power ``p`` / P_max, slacks
        (û, ẑ): numpy arrays, one per ``cvxpy.Parameter`` of :attr:`traj`."""
        qs = self.sc.to_solver(q)
        D = self._dist2(qs)
        gp = self.g * np.asarray(p, dtype=float)
        k_b = gp / (D["b"] * (D["b"] + gp) * LN2)
        a_e = 1.0 / ((1.0 + u_hat["e"]) * LN2)
        v = {"rgp": 2.0 * np.sqrt(gp), "k_b": k_b, "a_e": a_e}
        for i in "be":
            G = 2.0 * (qs - self.w[i])
            v[f"G_{i}"] = G
            v[f"h_{i}"] = D[i] - np.sum(G * qs, axis=1)
        # constants of (14), so the subproblem's value is (14) itself: the objective
        # carries -k_b (|q|^2 - 2 w_b.q), and -k_b (D_b - D̂_b) = -k_b (|q|^2 - 2 w_b.q)
        # + k_b (D̂_b - 1 - |w_b|^2)
        wb2 = float(self.w["b"] @ self.w["b"])
        v["const"] = np.asarray((np.log1p(gp / D["b"]) / LN2 + k_b * (D["b"] - 1.0 - wb2)).sum()
                                - (np.log1p(u_hat["e"]) / LN2 - a_e * u_hat["e"]).sum())
        if self.finite:
            v.update(self._dispersion_values(u_hat, z_hat))
        return v

    # ---- (18) P5: power -----------------------------------------------------------
    def _build_power(self) -> None:
        import cvxpy as cp

        N = self.N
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
        self._cvx["powr"] = {"problem": problem, "p": p, "u": u, "z": z, "par": par}

    def _power_values(self, q, u_hat: dict, z_hat: dict) -> dict:
        """The parameters of (18) at the fixed trajectory ``q`` [m] and slacks (û, ẑ)."""
        D = self._dist2(self.sc.to_solver(q))
        a_e = 1.0 / ((1.0 + u_hat["e"]) * LN2)
        v = {"gd_b": self.g / D["b"], "gd_e": self.g / D["e"], "a_e": a_e,
             "const": np.asarray(-(np.log1p(u_hat["e"]) / LN2 - a_e * u_hat["e"]).sum())}
        if self.finite:
            v.update(self._dispersion_values(u_hat, z_hat))
            # a slot that (13) holds off (û = ẑ = 0: u <= 0, so p = 0 by (8c)): without
            # Bob's rate (g / D_b = 0) its power only costs (Eve's term of (17) and z >=
            # 2 (g / D) p), so p = 0 is still the optimum, now with an interior
            v["gd_b"] = np.where(self._off(u_hat), 0.0, v["gd_b"])
        return v

    # ---- solving -------------------------------------------------------------------
    def _solve_cvxpy(self, key: str, values: dict, design: str) -> dict:
        """Write ``values`` into the CVXPY problem ``key``'s parameters and solve; returns
        (status, message, objective, design, u, z) as :meth:`_solve` does. Never raises
        for a solver failure: CVXPY turns some Clarabel failures into ``SolverError``."""
        import cvxpy as cp

        t = self.traj if key == "traj" else self.powr
        for name, value in values.items():
            t["par"][name].value = value
        problem = t["problem"]
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": the status says so and is recorded
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                # the SOC and log1p atoms have no C++ canonicalisation: ask for SciPy's
                # directly instead of letting CVXPY warn and fall back
                problem.solve(solver=cp.CLARABEL, verbose=self.verbose,
                              canon_backend=cp.SCIPY_CANON_BACKEND, **self.settings)
        except cp.error.SolverError as exc:
            return {"status": "solver_error", "message": str(exc).strip().splitlines()[0], "objective": None}
        except Exception as exc:  # e.g. a numerical failure inside the reductions
            return {"status": "solver_error", "message": f"{type(exc).__name__}: {exc}", "objective": None}
        out = {"status": str(problem.status), "message": "", "objective": problem.value}
        x = t[design].value
        if x is not None:
            out[design] = x
            out["u"] = {i: t["u"][i].value for i in "be"}
            out["z"] = {i: t["z"][i].value for i in "be"} if self.finite else None
        return out

    def _solve(self, key: str, values: dict, design: str) -> dict:
        if self.formulation == "cvxpy":
            return self._solve_cvxpy(key, values, design)
        return self._cone[key].solve(values)

    def _slacks(self, res: dict, out: dict) -> None:
        out["u"] = {i: np.maximum(res["u"][i], 0.0) for i in "be"}
        out["z"] = {i: np.maximum(res["z"][i], 0.0) if self.finite else np.zeros(self.N) for i in "be"}

    def trajectory_step(self, q, p, u_hat: dict, z_hat: dict) -> dict:
        """Solve (15) for fixed power ``p`` (units of P_max) around trajectory ``q`` [m]."""
        res = self._solve("traj", self._trajectory_values(q, p, u_hat, z_hat), "Q")
        out = {k: res[k] for k in ("status", "message", "objective")}
        if res.get("Q") is not None:
            out["q"] = self.sc.from_solver(res["Q"])
            self._slacks(res, out)
        return out

    def power_step(self, q, u_hat: dict, z_hat: dict) -> dict:
        """Solve (18) for the fixed trajectory ``q`` [m]; power in units of P_max."""
        res = self._solve("powr", self._power_values(q, u_hat, z_hat), "p")
        out = {k: res[k] for k in ("status", "message", "objective")}
        if res.get("p") is not None:
            out["p"] = np.clip(res["p"], 0.0, 1.0)
            if self.finite:
                # a slot on its way off ends at P ~ Clarabel's tolerance, not 0: off
                # (Algorithm 1 then keeps it off, see the module docstring)
                out["p"][out["p"] < self.OFF] = 0.0
            self._slacks(res, out)
        return out

    def tight_slacks(self, q, p, u=None, z=None) -> tuple[dict, dict]:
        """Slacks raised to feasibility of (8c), (8d) at design (q [m], p / P_max); for
        L < inf exactly 0 where p = 0 (the off slots of :meth:`_dispersion_values`)."""
        D = self._dist2(self.sc.to_solver(q))
        gam = {i: self.g * np.asarray(p) / D[i] for i in "be"}
        u = {i: gam[i] if u is None else np.maximum(u[i], gam[i]) for i in "be"}
        root = {i: sqrt_dispersion(u[i]) for i in "be"}
        z = {i: root[i] if z is None else np.maximum(z[i], root[i]) for i in "be"}
        if self.finite:
            off = np.asarray(p) == 0.0
            u = {i: np.where(off, 0.0, u[i]) for i in "be"}
            z = {i: np.where(off, 0.0, z[i]) for i in "be"}
        return u, z

    def is_dpp(self) -> bool:
        """True when CVXPY sees (15) and (18) as DPP (builds the CVXPY problems)."""
        return self.traj["problem"].is_dpp() and self.powr["problem"].is_dpp()


# ----------------------------------------------------------------------------------
# (15) and (18) in Clarabel's form
# ----------------------------------------------------------------------------------
#: Clarabel's status -> CVXPY's name for it (as cvxpy's Clarabel interface maps them),
#: so both formulations report alike
_CLARABEL_STATUS = {
    "Solved": "optimal", "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible", "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded", "AlmostDualInfeasible": "unbounded_inaccurate",
    "MaxIterations": "user_limit", "MaxTime": "user_limit",
}
_SOLUTION_PRESENT = ("optimal", "optimal_inaccurate", "user_limit")


class _Cone:
    """One subproblem as Clarabel data, min 1/2 x'Px + c'x s.t. Ax + s = b, s in K,
    with a sparsity pattern fixed at construction.

    A subclass lists A's entries once as (row, column) index arrays (``_assemble``), in
    the order in which its ``solve`` concatenates their values; ``A.data`` is then those
    values permuted into CSC order, so an update is one numpy gather. P is diagonal, on
    the columns ``p_cols``, values in that order. The first solve
    builds the Clarabel solver; later ones call its ``update`` (same pattern, no new
    symbolic factorisation), as CVXPY does for its cached Clarabel solver.
    """

    def _assemble(self, rows: np.ndarray, cols: np.ndarray, m: int, n: int, p_cols: np.ndarray) -> None:
        import scipy.sparse as sp

        order = np.lexsort((rows, cols))
        if np.any((np.diff(cols[order]) == 0) & (np.diff(rows[order]) == 0)):
            raise RuntimeError("duplicate entry in the Clarabel pattern")  # a bug here, not bad input
        self._order = order
        self._p_order = np.argsort(p_cols, kind="stable")
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=n))])
        self.A = sp.csc_matrix((np.zeros(rows.size), rows[order], indptr), shape=(m, n))
        self.A.has_sorted_indices = True
        p_ptr = np.zeros(n + 1, dtype=np.int64)
        p_ptr[p_cols + 1] = 1
        self.P = sp.csc_matrix((np.zeros(p_cols.size), p_cols[self._p_order], np.cumsum(p_ptr)), shape=(n, n))
        self.m, self.n = m, n
        self._solver = None

    def _settings(self):
        import clarabel

        st = clarabel.DefaultSettings()
        st.verbose = self.probs.verbose
        for name, value in self.probs.settings.items():
            setattr(st, name, value)
        return st

    def _clarabel_solve(self, A_vals, b, c, P_vals, offset: float) -> tuple[str, str, float | None, np.ndarray | None]:
        """(CVXPY-style status, Clarabel's status text, the maximised objective, x).

        An updated solver scales the new data with the equilibration it computed for the
        data it was built with (Clarabel's ``update``); a subproblem far from that data
        can then fail numerically where a solver built for it does not. So a failure of
        an updated solver is solved again by a new one, which later subproblems update.
        """
        self.A.data[:] = A_vals[self._order]
        self.P.data[:] = P_vals[self._p_order]
        if not (np.all(np.isfinite(self.A.data)) and np.all(np.isfinite(b)) and np.all(np.isfinite(c))
                and np.all(np.isfinite(self.P.data))):
            return "solver_error", "non-finite subproblem data", None, None
        updated = self._solver is not None
        status, text, sol = self._attempt(b, c)
        if status not in _SOLUTION_PRESENT and updated:
            log.debug("Clarabel: %s after an update; solving again with a new solver", text)
            self._solver = None
            status, text, sol = self._attempt(b, c)
        if status not in _SOLUTION_PRESENT:
            return status, text, None, None
        return status, text, -(sol.obj_val + offset), np.asarray(sol.x)

    def _attempt(self, b, c) -> tuple[str, str, object]:
        """One Clarabel solve of the current data: (CVXPY-style status, Clarabel's text,
        Clarabel's solution or None); builds the solver if there is none, else updates it."""
        import clarabel

        try:
            if self._solver is None:
                self._solver = clarabel.DefaultSolver(self.P, c, self.A, b, self.cones(), self._settings())
            else:
                self._solver.update(P=self.P.data, q=c, A=self.A.data, b=b)
            sol = self._solver.solve()
        except Exception as exc:  # noqa: BLE001  (a data error inside Clarabel: a status, as CVXPY does)
            self._solver = None
            return "solver_error", f"{type(exc).__name__}: {exc}", None
        text = str(sol.status)
        return _CLARABEL_STATUS.get(text, "solver_error"), text, sol



def _dispersion_rows(R: list, C: list, row: int, ix: dict, lhs) -> int:
    """Append the sparsity of z_b, z_e >= 0 and of (13) (one row per slot: the variable
    ``lhs(i)`` with z_i, i in "b", "e") to the row and column lists; the next free row."""
    ar = np.arange(ix["z_b"].size)
    for i in "be":  # z >= 0
        R.append(row + ar)
        C.append(ix[f"z_{i}"])
        row += ar.size
    for i in "be":  # (13)
        R += [row + ar] * 2
        C += [lhs(i), ix[f"z_{i}"]]
        row += ar.size
    return row


class _TrajectoryCone(_Cone):
    """(15) in Clarabel's form: the problem of :attr:`SCAProblems.traj`, with the slack
    l_i of (12) eliminated.

    l_i enters only the rotated cone u_i l_i >= g p (11a), which is monotone in l_i, and
    (12) l_i <= h_i + G_i.q; so some optimum has l_i = h_i + G_i.q, and the cone reads
    (u_i + h_i + G_i.q, 2 sqrt(g p), u_i - h_i - G_i.q) in SOC, which implies
    h_i + G_i.q >= 0 as (11a) implied l_i >= 0. The same feasible set of (q, u, z) and the
    same objective, with 2N variables and 2N rows fewer. u >= 0 (8e), also implied by the
    cone, stays as explicit rows: without them Clarabel can stall (InsufficientProgress;
    it did on the paper's T = 42 s, L = 100).


    Variables (solver units): x = [q (row-major, 2N), u_b, u_e, z_b, z_e] (z only for
    L < inf). Rows: Zero: q[0], q[N-1] (1b); Nonneg: u >= 0, z >= 0 (8e), (13)
    b_i u_i - zh_i z_i <= -r_i; SOC(3): (1a) (1, (q[n+1] - q[n]) / step) for n < N - 1,
    then (11a) for i = b, e. Each move's cone is written in units of the longest move
    (step = v_max dt / H): the same cone as (step, q[n+1] - q[n]), with entries of order
    one for every dt. Unscaled, its head shrinks with dt while the other cones' entries
    do not, and Clarabel (whose equilibration scales a cone as a whole) then needs two
    to three times the interior-point iterations at dt = 0.01 s (benchmarks/bench_sca.py).
    Objective: minimise -scale (14), i.e. scale (k_b |q|^2 -
    2 k_b w_b.q + a_e u_e + c_b z_b + c_e z_e) - scale const (``const`` of
    :meth:`SCAProblems._trajectory_values` carries -k_b |w_b|^2).
    """

    def __init__(self, probs: SCAProblems):
        self.probs = probs
        N, fin = probs.N, probs.finite
        ar = np.arange(N)
        ix = {"qx": 2 * ar, "qy": 2 * ar + 1, "u_b": 2 * N + ar, "u_e": 3 * N + ar}
        if fin:
            ix.update(z_b=4 * N + ar, z_e=5 * N + ar)
        n = (6 if fin else 4) * N
        R, C = [], []
        # Zero (1b): q[0] (x, y), q[N-1] (x, y)
        R.append(np.arange(4))
        C.append(np.array([ix["qx"][0], ix["qy"][0], ix["qx"][-1], ix["qy"][-1]]))
        row = 4
        for i in "be":  # u >= 0: -u <= 0
            R.append(row + ar)
            C.append(ix[f"u_{i}"])
            row += N
        if fin:
            row = _dispersion_rows(R, C, row, ix, lambda i: ix[f"u_{i}"])
        self.n_nonneg = row - 4
        # SOC (1a), cone k on rows 3k..3k+2: (1 | (qx[k+1] - qx[k]) / step | (qy[k+1] - qy[k]) / step)
        k = np.arange(N - 1)
        for a, off in (("qx", 1), ("qy", 2)):
            R += [row + 3 * k + off] * 2
            C += [ix[a][1:], ix[a][:-1]]
        row += 3 * (N - 1)
        for i in "be":  # (11a): (u + h + G.q | 2 sqrt(g p) | u - h - G.q)
            for off in (0, 2):
                R += [row + 3 * ar + off] * 3
                C += [ix[f"u_{i}"], ix["qx"], ix["qy"]]
            row += 3 * N
        self.ix = ix
        self._assemble(np.concatenate(R), np.concatenate(C), row, n, np.concatenate([ix["qx"], ix["qy"]]))
        self._n_soc = (N - 1) + 2 * N
        s = probs.scenario
        # the constant parts of A's values and b
        ones, one = np.ones(N - 1), np.ones(N)
        self._b_fixed = np.concatenate([probs.sc.to_solver(s.q_start), probs.sc.to_solver(s.q_end)])
        self._speed_vals = np.concatenate([-ones, ones, -ones, ones]) / probs.sc.step
        b_speed = np.zeros(3 * (N - 1))
        b_speed[0::3] = 1.0

        self._b_speed = b_speed
        self._minus_one = -one

    def cones(self):
        import clarabel

        return ([clarabel.ZeroConeT(4), clarabel.NonnegativeConeT(self.n_nonneg)]
                + [clarabel.SecondOrderConeT(3) for _ in range(self._n_soc)])

    def solve(self, v: dict) -> dict:
        probs, N, fin = self.probs, self.probs.N, self.probs.finite
        m1 = self._minus_one
        vals = [np.ones(4), m1, m1]
        b = [self._b_fixed, np.zeros(2 * N)]
        if fin:
            vals += [m1, m1]
            b.append(np.zeros(2 * N))
            for i in "be":
                vals += [v[f"bu_{i}"], -v[f"zh_{i}"]]
                b.append(-v[f"r_{i}"])
        vals.append(self._speed_vals)
        b.append(self._b_speed)
        for i in "be":
            G, h = v[f"G_{i}"], v[f"h_{i}"]
            vals += [m1, -G[:, 0], -G[:, 1], m1, G[:, 0], G[:, 1]]
            b_rot = np.empty(3 * N)
            b_rot[0::3], b_rot[1::3], b_rot[2::3] = h, v["rgp"], -h
            b.append(b_rot)
        sc, k_b = probs.scale, v["k_b"]
        c = np.zeros(self.n)
        wb = probs.w["b"]
        c[self.ix["qx"]] = -2.0 * sc * k_b * wb[0]
        c[self.ix["qy"]] = -2.0 * sc * k_b * wb[1]
        c[self.ix["u_e"]] = sc * v["a_e"]
        if fin:
            c[self.ix["z_b"]] = sc * probs.c["b"]
            c[self.ix["z_e"]] = sc * probs.c["e"]
        P_vals = np.concatenate([2.0 * sc * k_b, 2.0 * sc * k_b])
        status, text, obj, x = self._clarabel_solve(np.concatenate(vals), np.concatenate(b), c, P_vals,
                                                    -sc * float(v["const"]))
        out = {"status": status, "message": text if status != "optimal" else "", "objective": obj}
        if x is not None:
            ix = self.ix
            out["Q"] = np.column_stack([x[ix["qx"]], x[ix["qy"]]])
            out["u"] = {i: x[ix[f"u_{i}"]] for i in "be"}
            out["z"] = {i: x[ix[f"z_{i}"]] for i in "be"} if fin else None
        return out


class _PowerCone(_Cone):
    """(18) in Clarabel's form: the problem of :attr:`SCAProblems.powr`, with the slack
    u_i of (8c) eliminated.

    u_i >= g p / D_i (8c) is linear in p here (q fixed), and every other term wants u_i
    small: -a_e u_e in (17) (a_e > 0) and -b_i u_i in (13) (b_i > 0), whose z_i the
    objective pushes down; so the optimum has u_i = g p / D_i (for L = inf, u_b enters
    nothing else and is reported at that value too). Substituting it leaves (3a), (3b),
    (13) with b_i g / D_i on p, and (17) with a_e g / D_e on p.

    Variables: x = [p, t, z_b, z_e] (z only for L < inf; t[n] <= log(1 + g p[n] / D_b[n])
    as CVXPY's log1p canonicalisation writes it). Rows: Nonneg: -p <= 0, p <= 1 (3b),
    sum p <= N P_bar / P_max (3a), z >= 0 (8e), (13); exponential cones (t, 1, 1 + gd_b p)
    (CVXPY's and Clarabel's order: y exp(x / y) <= z). Objective: minimise -scale (17).
    """

    def __init__(self, probs: SCAProblems):
        self.probs = probs
        N, fin = probs.N, probs.finite
        ar = np.arange(N)
        ix = {"p": ar, "t": N + ar}
        if fin:
            ix.update(z_b=2 * N + ar, z_e=3 * N + ar)
        n = (4 if fin else 2) * N
        R = [ar, N + ar, np.full(N, 2 * N)]  # -p <= 0, p <= 1, sum p <= budget
        C = [ix["p"]] * 3
        row = 2 * N + 1
        if fin:
            row = _dispersion_rows(R, C, row, ix, lambda i: ix["p"])
        self.n_nonneg = row
        # exponential cones, rows 3n, 3n+1, 3n+2: (t | 1 | 1 + gd_b p)
        R += [row + 3 * ar, row + 3 * ar + 2]
        C += [ix["t"], ix["p"]]
        row += 3 * N
        self.ix = ix
        self._assemble(np.concatenate(R), np.concatenate(C), row, n, np.zeros(0, dtype=np.int64))
        s = probs.scenario
        one = np.ones(N)
        self._vals_fixed = np.concatenate([-one, one, one])
        self._b_fixed = np.concatenate([np.zeros(N), one, [N * s.p_avg / s.p_max]])
        b_exp = np.ones(3 * N)
        b_exp[0::3] = 0.0
        self._b_exp = b_exp
        self._minus_one = -one

    def cones(self):
        import clarabel

        return [clarabel.NonnegativeConeT(self.n_nonneg)] + [clarabel.ExponentialConeT() for _ in range(self.probs.N)]

    def solve(self, v: dict) -> dict:
        probs, N, fin = self.probs, self.probs.N, self.probs.finite
        m1 = self._minus_one
        vals, b = [self._vals_fixed], [self._b_fixed]
        if fin:
            vals += [m1, m1]
            b.append(np.zeros(2 * N))
            for i in "be":
                vals += [v[f"bu_{i}"] * v[f"gd_{i}"], -v[f"zh_{i}"]]
                b.append(-v[f"r_{i}"])
        vals += [m1, -v["gd_b"]]
        b.append(self._b_exp)
        sc = probs.scale
        c = np.zeros(self.n)
        c[self.ix["p"]] = sc * v["a_e"] * v["gd_e"]
        c[self.ix["t"]] = -sc / LN2
        if fin:
            c[self.ix["z_b"]] = sc * probs.c["b"]
            c[self.ix["z_e"]] = sc * probs.c["e"]
        status, text, obj, x = self._clarabel_solve(np.concatenate(vals), np.concatenate(b), c, np.zeros(0),
                                                    -sc * float(v["const"]))
        out = {"status": status, "message": text if status != "optimal" else "", "objective": obj}
        if x is not None:
            p = x[self.ix["p"]]
            out["p"] = p
            out["u"] = {i: v[f"gd_{i}"] * p for i in "be"}  # (8c) at equality (class docstring)
            out["z"] = {i: x[self.ix[f"z_{i}"]] for i in "be"} if fin else None
        return out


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
               rebuild: bool = False, formulation: str = "clarabel") -> dict:
    """Algorithm 1 of the paper from (q0 [m], P0 [W]).

    Each iteration solves (15) (skipped when ``fixed_trajectory``, the POFT scheme)
    and then (18); stops when the fractional increase of the exact AESR is below
    ``tau`` (the paper's rule; a decrease is such an increase, and then the iterate
    before it, the better one, is returned), at ``max_iter`` iterations, or when a
    subproblem does not return an optimal (or optimal_inaccurate) point. Only designs
    that pass :func:`nlpsec.model.check_feasible` are accepted as iterates, so the
    returned design is always a feasible one. ``rebuild=True`` rebuilds the subproblems
    every iteration (the naive loop, for the benchmark); ``formulation`` chooses how they
    are solved (:class:`SCAProblems`).
    """
    t0 = time.perf_counter()
    probs = SCAProblems(scenario, clarabel, verbose, formulation)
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
            probs = SCAProblems(scenario, clarabel, verbose, formulation)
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
        if new_value - value <= tau * max(abs(value), 1e-12):
            # the paper's rule: the fractional increase is below tau (a decrease is one);
            # Algorithm 1 does not decrease in exact arithmetic, so a decrease is the
            # subproblems' tolerance and the better iterate, the previous one, is kept
            status, message = "local_optimum", f"fractional AESR increase below tau = {tau:g}"
            if new_value >= value:
                q, p, value = q_new, p_new, new_value
            else:
                message += f"; the last iteration lowered the AESR by {value - new_value:.3g}: its start is returned"
            break
        q, p, value = q_new, p_new, new_value
    # optimal_inaccurate subproblems are accepted (their iterates passed the feasibility
    # check) and counted; the run is "inaccurate" only if its last iteration was
    n_inacc = sum(1 for h in history for k in ("trajectory_status", "power_status") if h.get(k) == "optimal_inaccurate")
    last = history[-1]
    if status == "local_optimum" and "optimal_inaccurate" in (last.get("trajectory_status"), last.get("power_status")):
        status, message = "inaccurate", message + "; the last subproblem was optimal_inaccurate"
    return {"q": q, "P": p * scenario.p_max, "aesr": value, "status": status, "message": message,
            "iterations": len(history) - 1, "history": history, "decreases": decreases,
            "wall_time": time.perf_counter() - t0, "setup_time": setup,
            "is_dpp": probs.is_dpp() if formulation == "cvxpy" else None,
            "inaccurate_subproblems": n_inacc}


def run_start(scenario: Scenario, task, fixed: bool, options: dict) -> StartResult:
    """Algorithm 1 from one :class:`nlpsec.multistart.StartTask`."""
    kw = {k: options[k] for k in ("tau", "clarabel", "verbose", "rebuild", "formulation")}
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
        iterations per subproblem), ``verbose``, ``rebuild``, ``formulation``
        (``"clarabel"``, the default: (15) and (18) assembled directly in Clarabel's
        form; ``"cvxpy"``: the CVXPY DPP problems that define them, compiled once per
        start, which costs O(N^2) time and memory; see :class:`SCAProblems`).
    """
    opts = merge_options("sca", options, _DEFAULTS, starts)
    if isinstance(opts["sca_max_iter"], bool) or not isinstance(opts["sca_max_iter"], int) or opts["sca_max_iter"] < 1:
        raise ValueError(f"sca_max_iter must be an integer >= 1, got {opts['sca_max_iter']!r}")
    if not opts["tau"] > 0:
        raise ValueError(f"tau must be > 0, got {opts['tau']!r}")
    if opts["clarabel"] is not None and not isinstance(opts["clarabel"], dict):
        raise ValueError(f"clarabel must be a dict of Clarabel settings, got {opts['clarabel']!r}")
    if opts["formulation"] not in SCAProblems.FORMULATIONS:
        raise ValueError(f"formulation must be one of {SCAProblems.FORMULATIONS}, got {opts['formulation']!r}")
    user = check_init(scenario, init)
    return multistart.solve(scenario, "sca", scheme, scheme_trajectory, starts=starts, seed=seed,
                            workers=workers, init=user, callback=callback, options=opts)
