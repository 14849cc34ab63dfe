"""Quick start: the paper's scenario solved three ways, against the certified optimum.

Run: ``python examples/quick_start.py`` (seconds). The README's example, line for line
(tests/docs/test_examples.py checks that they stay the same; the README's test runs it
and compares what it prints with the output the README shows).
"""

import nlpsec

s = nlpsec.Scenario.paper(T=60.0, L=400)          # the paper's Section IV, T = 60 s
sca = nlpsec.solve(s, backend="sca")               # the paper's Algorithm 1
nlp = nlpsec.solve(s, backend="nlp", starts=8)     # multi-start Ipopt on problem (7)
opt = nlpsec.solve(s, backend="global")            # a design with a certified bound
for sol in (sca, nlp, opt):
    print(f"{sol.backend:6} AESR {sol.aesr:.5f} bits/channel use  {sol.status}")
print(f"no design beats {opt.upper_bound:.5f}: the SCA is within "
      f"{100 * (1 - sca.aesr / opt.upper_bound):.2f} % of the optimum, the NLP within "
      f"{100 * (1 - nlp.aesr / opt.upper_bound):.2f} %")
