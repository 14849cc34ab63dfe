"""What every benchmark writes: its numbers with the machine, date, commit and command
inside, as ``benchmarks/results/<name>.json`` (the docs' performance page reads these).

    from record import write            # a sibling module: run benchmarks as scripts
    write("global", {"rows": rows}, argv)
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    """The machine the numbers were measured on, and its load when they were."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count()
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": cpus, "python": platform.python_version(), "load_average": load}


def commit() -> str | None:
    """The git commit of the code measured (with ``+dirty`` when the tree has changes)."""
    def git(*args):
        try:
            out = subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    head = git("rev-parse", "HEAD")
    if head and git("status", "--porcelain", "--untracked-files=no"):
        head += "+dirty"
    return head


def write(name: str, data: dict, argv=None, out: Path | None = None) -> Path:
    """``benchmarks/results/<name>.json`` (or ``out``): machine, date, commit, command, then ``data``."""
    path = Path(out) if out is not None else RESULTS / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    argv = sys.argv[1:] if argv is None else list(argv)
    doc = {"machine": machine(), "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "commit": commit(), "command": " ".join(["python", f"benchmarks/{Path(sys.argv[0]).name}", *argv]), **data}
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path
