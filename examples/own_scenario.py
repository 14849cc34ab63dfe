"""Your own scenario: build it, save it for the command lines, solve and certify it.

Run: ``python examples/own_scenario.py [OUT.json]`` (a few seconds). Writes the scenario
to OUT.json (default ``my_scenario.json``) in the ``Scenario.to_json`` format, which
``python -m nlpsec solve --scenario OUT.json`` and the harness's ``--scenario`` read.
"""

import sys
from pathlib import Path

import nlpsec

out = Path(sys.argv[1] if len(sys.argv) > 1 else "my_scenario.json")
mine = nlpsec.Scenario(
    T=50.0, L=1000, bob=(0.0, 60.0), eve=(120.0, -80.0),
    q_start=(-200.0, 150.0), q_end=(200.0, 150.0),
)
out.write_text(mine.to_json())
print(f"wrote {out}; solve it from the shell with: python -m nlpsec solve --scenario {out}")

bound = nlpsec.upper_bound(mine)
for backend, options in (("sca", {}), ("nlp", {"starts": 8})):
    sol = nlpsec.solve(mine, backend=backend, **options)
    gap = (bound.value - sol.aesr) / bound.value
    print(f"{backend}: AESR {sol.aesr:.6f} ({sol.status}), certified gap {100 * gap:.3f} %")
print(f"certified upper bound {bound.value:.6f} ({bound.status})")
