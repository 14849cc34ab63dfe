"""The Lagrangian floor of the chain relaxation at the paper's T = 25 s, L = 400.

    python benchmarks/lagrangian_floor.py [--T 25] [--L 400]

At any multiplier λ of the budget (3a) the chain's bound is at least the Lagrangian
λ P_bar + (1/N) Σ_n max_P (R_n(P) - λ P)^+ (times 1 - eps) at *every* feasible
trajectory. This prints it, on 20,001 powers per slot, at the trajectories the global
backend chooses its λ from: the NLP's design, and the NLP's trajectories fitted to the
allocations either side of the design's λ (``nlpsec.relax.split_allocations``,
``globalopt.fitted_design``), at the design's λ and at the chain's λ
(``nlpsec.relax.design_lambda`` over all of them; ``nlpsec.relax.lagrangian_bound``). A design's AESR / 0.99 is the bound
a 1 % certificate needs. The trajectories are lower estimates of the floor: Ipopt's
local optima, not a maximum over all trajectories.
"""

from __future__ import annotations

import argparse

import numpy as np

from nlpsec import Scenario, solve
from nlpsec.backends.globalopt import fitted_design
from nlpsec.relax import Slots, design_lambda, lagrangian_bound, lambda_ceiling, split_allocations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--T", type=float, default=25.0)
    ap.add_argument("--L", type=float, default=400.0)
    args = ap.parse_args()
    s = Scenario.paper(T=args.T, L=args.L)
    sol = solve(s, backend="nlp", seed=0)
    q = sol.trajectory
    print(f"design AESR {sol.aesr:.6f}, 1 % line {sol.aesr / 0.99:.6f}")
    hi = lambda_ceiling(Slots.of(s, 1e-6))
    lam0 = design_lambda(s, q, lam_hi=hi)
    allocs = split_allocations(s, q, lam0)
    trajs = [("design", q)]
    for P in allocs:
        d = fitted_design(s, q, P, seed=0)
        name = f"fitted to {int(np.sum(P > 0))} slots on, {np.mean(P) / s.p_avg:.3f} of the budget"
        if d is not None:
            trajs.append((name, d[0]))
        else:
            print(name + ": the NLP found no feasible point")
    lam = design_lambda(s, q, lam_hi=hi, others=[t for _, t in trajs[1:]])
    print(f"design's λ {lam0:.6f}, chain's λ {lam:.6f} [1/W]")
    for name, t in trajs:
        at0, at = (lagrangian_bound(s, t, x, points=20001) for x in (lam0, lam))
        print(f"{name:45s} at design's λ {at0:.6f}, at chain's λ {at:.6f}")


if __name__ == "__main__":
    main()
