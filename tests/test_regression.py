"""Regression on objective values: every scheme x backend on the paper scenario at
T in {42, 60} s and L in {100, 400, 1000}.

The values in regression_values.json were copied from results/gap.json of the default
study (``python -m compare.gap``: 32 NLP starts, seed 0) by
``python tests/regression_values.py``; this suite solves each case again.
"""

import json
import pathlib

import pytest

from nlpsec import Scenario

from conftest import assert_valid_solution, solved

VALUES = json.loads((pathlib.Path(__file__).parent / "regression_values.json").read_text())

# Both backends converge tightly (Ipopt tol 1e-9, Clarabel 1e-8 with tau = 1e-6):
# repeated runs agree to ~1e-8. 2e-6 absolute allows another BLAS/MUMPS build, and is
# far below the 1e-4 or more that separates distinct local optima here.
ATOL = 2e-6
# Algorithm 1 stops on the paper's rule (one iteration's fractional gain below tau =
# 1e-6), and at T = 42 s, L = 100 it still creeps by 1-3e-6 per iteration there, with
# one small step (3e-8) ending it: where that step falls depends on the last digits of
# Clarabel's solves. Measured on two machines: jtpo 0.5610471 and 0.5610478, poft
# 0.5475673 and 0.5475649 (iterations 43 against 44 or more; tau = 1e-10 goes on to
# 0.5475717). 1e-5 covers that creep and is still 10 times below the local optima's
# separation; the other SCA cases moved by at most 5e-7 (the ftp-inf ones) or 1e-8.
SCA_ATOL = 1e-5

CASES = [(k, v) for k, v in VALUES["values"].items()]


@pytest.mark.parametrize("key, expected", CASES, ids=[k for k, _ in CASES])
def test_aesr(key, expected):
    T, L, scheme, backend = key.split("/")
    scenario = Scenario.paper(T=float(T), L=float(L))
    kw = {"starts": VALUES["starts"]} if backend == "nlp" else {}
    # the same solve as test_nlp.test_jtpo_regression and test_sca.test_regression (L = 400)
    sol = solved(scenario, backend=backend, scheme=scheme, seed=VALUES["seed"], **kw)
    assert sol.success, sol.message
    assert_valid_solution(sol)
    assert sol.aesr == pytest.approx(expected, abs=SCA_ATOL if backend == "sca" else ATOL)
