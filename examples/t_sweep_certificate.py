"""A sweep over the flight period T with the certificate: how far the paper's SCA and the
multi-start NLP are from the global optimum as the flight gets shorter.

Run: ``python examples/t_sweep_certificate.py [--T 40 50 60] [--L 400] [--work-limit W]
[--plot sweep.png]``. Each T takes from a few seconds (long flights) to the global
backend's whole work budget (short flights, where the UAV must turn before it reaches
Bob): the default sweep takes minutes. A short flight may end with status ``max_iter``
(the budget was spent first): its bound is then valid but looser, so the printed gaps are
still guarantees.
"""

import argparse

import nlpsec

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--T", type=float, nargs="+", default=[30.0, 35.0, 40.0, 45.0, 50.0, 60.0, 70.0, 80.0],
                help="flight periods [s]")
ap.add_argument("--L", type=float, default=400.0, help="blocklength [channel uses]")
ap.add_argument("--starts", type=int, default=16, help="NLP starts")
ap.add_argument("--work-limit", type=int, default=None,
                help="the global backend's work budget per T (default: the backend's)")
ap.add_argument("--plot", default=None, help="also draw the certified gaps into this file")
args = ap.parse_args()

rows = []
print(f"{'T [s]':>6} {'SCA':>9} {'NLP':>9} {'global':>9} {'bound':>9} {'SCA gap':>8} {'NLP gap':>8}  status")
for T in args.T:
    s = nlpsec.Scenario.paper(T=T, L=args.L)
    sca = nlpsec.solve(s, backend="sca")
    nlp = nlpsec.solve(s, backend="nlp", starts=args.starts)
    budget = {} if args.work_limit is None else {"work_limit": args.work_limit}
    opt = nlpsec.solve(s, backend="global", starts=args.starts, init=nlp, **budget)
    ub = opt.upper_bound
    gaps = [(ub - sol.aesr) / ub if ub > 0 else 0.0 for sol in (sca, nlp)]
    rows.append((T, *gaps))
    print(f"{T:6g} {sca.aesr:9.5f} {nlp.aesr:9.5f} {opt.aesr:9.5f} {ub:9.5f} "
          f"{100 * gaps[0]:7.3f}% {100 * gaps[1]:7.3f}%  {opt.status}")

if args.plot:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3))
    ax.semilogy([r[0] for r in rows], [max(100 * r[1], 1e-4) for r in rows], "o--", label="SCA (Algorithm 1)")
    ax.semilogy([r[0] for r in rows], [max(100 * r[2], 1e-4) for r in rows], "s-", label="multi-start NLP")
    ax.set_xlabel("T [s]")
    ax.set_ylabel("certified gap [%]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.plot, dpi=150)
    print(f"wrote {args.plot}")
