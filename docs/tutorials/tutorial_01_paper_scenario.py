"""
The paper's scenario, end to end
================================

A UAV flies from :math:`q_I = (200, 100)` m to :math:`q_F = (200, -100)` m at 100 m
altitude in T = 60 s and sends confidential data to Bob at (0, 0) while Eve listens at
(400, 0). Each of the N = 60 slots carries a block of L = 400 channel uses, so the secrecy
rate of each slot is the finite-blocklength rate of eq. (4), and the design (trajectory
and power) maximises the average effective secrecy rate (AESR) of problem (7).

This tutorial solves that scenario three ways and compares them against a certified
bound on the optimum:

1. the paper's Algorithm 1 (``backend="sca"``),
2. a multi-start NLP solved by Ipopt (``backend="nlp"``),
3. the global backend, which returns a design together with a certified upper bound
   (``backend="global"``).
"""

# %%
# The scenario
# ------------
# :meth:`nlpsec.Scenario.paper` is Section IV of the paper; keyword arguments override
# single fields. Units are metres, seconds and watts: ``p_max_dbm=20`` is 0.1 W and the
# average-power budget is half of it.
import matplotlib.pyplot as plt
import numpy as np

import nlpsec

s = nlpsec.Scenario.paper(T=60.0, L=400)
print(f"N = {s.N} slots of {s.dt:g} s, v_max dt = {s.step:g} m per move")
print(f"P_max = {s.p_max:g} W, P_bar = {s.p_avg:g} W, xi0 = {s.xi0:g} per W")
print(f"Bob at {s.bob} m, Eve at {s.eve} m, L = {s.L:g} channel uses")

# %%
# The paper's Algorithm 1
# -----------------------
# The SCA alternates the convex trajectory subproblem (15) and the power subproblem (18)
# from the paper's start (the straight line q_I -> q_F at P = P_bar) until the AESR
# rises by less than a fraction tau. Its result is a local optimum: the status says so.
sca = nlpsec.solve(s, backend="sca")
print(f"SCA: AESR {sca.aesr:.5f} bits/channel use, {sca.iterations} iterations, {sca.status}")

aesr_per_iteration = [h["aesr"] for h in sca.history]
fig, ax = plt.subplots(figsize=(5, 3))
ax.plot(range(len(aesr_per_iteration)), aesr_per_iteration, "o-")
ax.set_xlabel("Algorithm 1 iteration")
ax.set_ylabel("AESR [bits/channel use]")
ax.set_title("Convergence of the SCA")
fig.tight_layout()

# %%
# The multi-start NLP
# -------------------
# The NLP backend poses (7) directly and solves it with Ipopt from several starts, then
# runs a local search over which slots transmit (the choice that separates the local
# optima). Eight starts are enough here; the default is 32.
nlp = nlpsec.solve(s, backend="nlp", starts=8)
print(f"NLP: AESR {nlp.aesr:.5f}, {nlp.n_local_optima} distinct local optima among the starts, {nlp.status}")
print(f"the NLP's design is {100 * (nlp.aesr / sca.aesr - 1):.2f} % better than the SCA's")

# %%
# The certificate
# ---------------
# Both designs are local optima. :func:`nlpsec.upper_bound` bounds what *any* feasible
# design can reach, so (bound - AESR) / bound is a guaranteed distance from the global
# optimum: the *certified gap*. The global backend computes that bound, searches for a
# design and stops when the gap is below ``tol`` (status ``optimal``) or its budget of
# work is spent (status ``max_iter``, with the best design and bound found); it takes a
# bound already computed as ``bound=``.
bound = nlpsec.upper_bound(s)
print(f"certified upper bound {bound.value:.5f} ({bound.status})")
for sol in (sca, nlp):
    print(f"{sol.backend}: certified gap {100 * (bound.value - sol.aesr) / bound.value:.3f} %")

opt = nlpsec.solve(s, backend="global", tol=1e-3, bound=bound)
print(f"global: AESR {opt.aesr:.5f}, bound {opt.upper_bound:.5f}, "
      f"certified gap {100 * opt.certified_gap:.3f} %, {opt.status}")

# %%
# ``Solution.certificate`` records what was certified and why the run stopped. When the
# gap closes below ``tol`` with the first bound alone, ``stopped_by`` is ``"tol"`` and the
# chain relaxation, which tightens the bound on short flights, runs no round.
cert = opt.certificate
print(f"certified: {cert.certified}, stopped by: {cert.stopped_by}, design from: {cert.best_from}, "
      f"chain rounds: {cert.chain_rounds}")
print(f"first bound {cert.first_bound:.5f} at multiplier lambda = {cert.lam:.3f} per W")

# %%
# The designs
# -----------
# The SCA and the NLP fly almost the same path (to a point near Bob on the side away
# from Eve, hover, and back); they differ in which slots transmit and with what power.
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
for sol, style in ((sca, "--"), (nlp, "-")):
    q = sol.trajectory
    ax1.plot(q[:, 0], q[:, 1], style, label=f"{sol.backend} ({sol.aesr:.4f})")
    ax2.plot(np.arange(1, s.N + 1), 1e3 * sol.power, style, label=sol.backend)
ax1.plot(*s.bob, "g^", ms=9, label="Bob")
ax1.plot(*s.eve, "rv", ms=9, label="Eve")
ax1.plot(*zip(s.q_start, s.q_end), "ks", ms=5)
ax1.set_xlabel("x [m]")
ax1.set_ylabel("y [m]")
ax1.set_aspect("equal")
ax1.legend(fontsize=8)
ax2.axhline(1e3 * s.p_avg, color="grey", lw=0.8, label="P_bar")
ax2.set_xlabel("slot n")
ax2.set_ylabel("P[n] [mW]")
ax2.legend(fontsize=8)
fig.tight_layout()

# %%
# The per-slot secrecy rates
# --------------------------
# ``Solution.rates`` is [R_s[n]]^+ of eq. (4), evaluated by the exact model on the
# returned design; the AESR is (1 - eps_bob) times their mean.
fig, ax = plt.subplots(figsize=(5, 3))
for sol, style in ((sca, "--"), (nlp, "-")):
    ax.plot(np.arange(1, s.N + 1), sol.rates, style, label=sol.backend)
ax.set_xlabel("slot n")
ax.set_ylabel("R_s[n] [bits/channel use]")
ax.legend()
fig.tight_layout()
print(f"AESR recomputed from the rates: {(1 - s.eps_bob) * nlp.rates.mean():.5f}")
