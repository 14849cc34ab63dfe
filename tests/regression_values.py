"""Copy the paper cases' AESRs from a harness run into tests/regression_values.json.

    python tests/regression_values.py [results/gap.json]
"""

import json
import pathlib
import sys

src = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/gap.json")
doc = json.loads(src.read_text())
values = {}
for case in doc["cases"]:
    s = case["scenario"]
    if s["T"] in (42.0, 60.0) and float(s["L"]) in (100.0, 400.0, 1000.0):
        for r in case["rows"]:
            if r["aesr"] is not None:
                values[f"{s['T']:g}/{float(s['L']):g}/{r['scheme']}/{r['backend']}"] = r["aesr"]
# the command as the study records it (gap.json); the commit from the run's record beside
# the tables (run.json, not in git), "unknown" without it
run_file = src.with_name("run.json")
run = json.loads(run_file.read_text()) if run_file.exists() else {}
study = doc["study"]
out = {"_comment": f"copied from {src} ({study['command']}, commit {run.get('commit', 'unknown')})",
       "seed": study["seed"], "starts": study["starts"], "values": dict(sorted(values.items()))}
(pathlib.Path(__file__).parent / "regression_values.json").write_text(json.dumps(out, indent=1) + "\n")
print(f"{len(values)} values written")
