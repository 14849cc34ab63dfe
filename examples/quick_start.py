"""Quick start: the paper's scenario solved three ways, against the certified optimum.

Run: ``python examples/quick_start.py`` (a few seconds). Prints each backend's AESR and
status, and how far each design is from the global optimum at most.
"""

import nlpsec

s = nlpsec.Scenario.paper(T=60.0, L=400)
sca = nlpsec.solve(s, backend="sca")
nlp = nlpsec.solve(s, backend="nlp", starts=8)
opt = nlpsec.solve(s, backend="global", time_limit=30)
print(f"certified upper bound on the optimum: {opt.upper_bound:.6f} bits/channel use")
for sol in (sca, nlp, opt):
    gap = (opt.upper_bound - sol.aesr) / opt.upper_bound
    print(f"{sol.backend:6} AESR {sol.aesr:.6f}  {sol.status:13}  at most {100 * gap:.3f} % below the optimum")
