"""The scripts in examples/ run from an empty directory; the long sweep only with -m slow."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def _run(tmp_path, *argv, timeout=600):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, *map(str, argv)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    return proc.stdout


def test_every_example_is_tested():
    assert {p.name for p in EXAMPLES.glob("*.py")} == {"quick_start.py", "own_scenario.py",
                                                       "t_sweep_certificate.py"}


def test_quick_start_is_the_readme_example():
    """Its run is the README's sample test (tests/docs/test_docs_samples.py)."""
    readme = (ROOT / "README.md").read_text()
    block = readme.split("```python\n", 1)[1].split("```", 1)[0]
    code = (EXAMPLES / "quick_start.py").read_text()
    assert code.split('"""', 2)[2].strip() == block.strip()


def test_own_scenario_writes_a_file_the_cli_reads(tmp_path):
    out = _run(tmp_path, EXAMPLES / "own_scenario.py", "mine.json")
    assert "certified gap" in out
    import nlpsec

    mine = nlpsec.Scenario.from_json((tmp_path / "mine.json").read_text())
    assert mine.bob == (0.0, 60.0)


def test_t_sweep_short(tmp_path):
    """The sweep's machinery on one long flight (seconds); the full sweep is slow."""
    out = _run(tmp_path, EXAMPLES / "t_sweep_certificate.py", "--T", "60", "--starts", "2",
               "--plot", "sweep.png")
    assert (tmp_path / "sweep.png").is_file()
    assert "optimal" in out


@pytest.mark.slow
def test_t_sweep_full(tmp_path):
    out = _run(tmp_path, EXAMPLES / "t_sweep_certificate.py", "--plot", "sweep.png", timeout=3600)
    assert len([line for line in out.splitlines() if line.strip()[:1].isdigit()]) == 8
