"""Time the documented commands as a new user runs them: each in a fresh clone.

``python docs/tools/time_commands.py`` clones this repository's HEAD into a temporary
directory, runs each Quick start command of the README there (a new virtual environment,
the install, then the study or the test suite), and writes the wall times to
``benchmarks/results/commands.json`` with the machine, the date and the commit. With
``--figures`` it also times the harness's other documented commands in the first clone
(the random-geometry study takes minutes). The README's Quick start sentences and the
docs' "how long" table are generated from that file (``python docs/_ext/nlpsec_docs.py
--readme`` rewrites the README's).

Run it on a quiet machine: the times are what a user waits, install included, and they
grow with whatever else runs.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "benchmarks" / "results" / "commands.json"
sys.path.insert(0, str(ROOT / "benchmarks"))

from record import commit as git_commit, machine  # noqa: E402  (what every benchmark records)

WHAT = {
    "quickstart-study": "the default study into results/ (tables, figures, the check against the paper)",
    "quickstart-tests": "the test suite",
}
#: The harness's other documented commands, run in the first clone's environment.
FIGURES = [
    ("replot", "python -m compare.gap --replot results", "every figure redrawn from results/gap.json"),
    ("quick", "python -m compare.gap --quick", "a small study into results/quick/"),
    ("study-global", "python -m compare.gap --backends nlp sca global",
     "the default study with a certified design per case"),
    ("geometries", "python -m compare.gap --T 60 --L 400 --schemes jtpo --backends nlp sca global --geometries 50",
     "50 random whole scenarios, into results/quick/"),
]


def quickstart_commands() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Quick start", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    return [line.strip() for line in block.strip().splitlines()]


def user_env() -> dict:
    """The environment without this process's virtual environment."""
    env = dict(os.environ)
    venv = env.pop("VIRTUAL_ENV", None)
    if venv:
        env["PATH"] = os.pathsep.join(p for p in env["PATH"].split(os.pathsep) if not p.startswith(venv))
    env.pop("PYTHONPATH", None)
    return env


def timed(command: str, cwd: Path, log: Path) -> dict:
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        proc = subprocess.run(["bash", "-c", command], cwd=cwd, env=user_env(), stdout=fh,
                              stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    return {"command": command, "wall_time": round(time.perf_counter() - t0, 1), "status": proc.returncode}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figures", action="store_true", help="also time the harness's other documented commands")
    ap.add_argument("--out", type=Path, default=OUT, help=f"the result file (default: {OUT.relative_to(ROOT)})")
    args = ap.parse_args(argv)
    commit = git_commit()
    if commit and commit.endswith("+dirty"):
        commit = commit.removesuffix("+dirty")
        print("note: the working tree has uncommitted changes; the clone measures HEAD", file=sys.stderr)
    before = machine()
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    records = []
    with tempfile.TemporaryDirectory(prefix="nlpsec-time-") as tmp:
        clones = []
        for k, command in enumerate(quickstart_commands()):
            name = "quickstart-study" if "compare.gap" in command else "quickstart-tests"
            clone = Path(tmp) / f"clone{k}"
            subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
            clones.append(clone)
            print(f"running {command!r} in {clone} ...", file=sys.stderr, flush=True)
            rec = timed(command, clone, Path(tmp) / f"{name}.log")
            records.append({"name": name, "what": WHAT[name], **rec})
            print(f"  {rec['wall_time']} s, exit {rec['status']}", file=sys.stderr)
        if args.figures and clones:
            for name, command, what in FIGURES:
                print(f"running {command!r} ...", file=sys.stderr, flush=True)
                rec = timed(f". .venv/bin/activate && {command}", clones[0], Path(tmp) / f"{name}.log")
                rec["command"] = command
                records.append({"name": name, "what": what, **rec})
                print(f"  {rec['wall_time']} s, exit {rec['status']}", file=sys.stderr)
    after = machine()
    doc = {
        "command": "python docs/tools/time_commands.py" + (" --figures" if args.figures else ""),
        # load averages (1, 5, 15 min) when the runs started and when they ended
        "machine": {**before, "load_average_after": after["load_average"]},
        "date": started,
        "commit": commit,
        "commands": records,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0 if all(r["status"] == 0 for r in records) else 1


if __name__ == "__main__":
    sys.exit(main())
