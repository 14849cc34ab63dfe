import json
import pathlib

import numpy as np
import pytest

from nlpsec import Scenario, aesr, check_feasible

REFERENCE = json.loads((pathlib.Path(__file__).parent / "reference_values.json").read_text())


def assert_valid_solution(sol, tol=1e-6):
    """The independent check every returned solution must pass: feasible for (7), and
    its reported AESR equal to the exact model's value on its own point."""
    assert sol.aesr is not None, f"no feasible point: {sol.status}: {sol.message}"
    report = check_feasible(sol.scenario, sol.trajectory, sol.power, tol=tol)
    assert report.ok, str(report)
    assert sol.aesr == aesr(sol.scenario, sol.trajectory, sol.power)
    assert np.isfinite(sol.aesr)


@pytest.fixture(scope="session")
def paper60():
    return Scenario.paper(T=60.0)


@pytest.fixture(scope="session")
def paper42():
    return Scenario.paper(T=42.0)
