import json
import math

import pytest

from nlpsec import InfeasibleScenarioError, Scenario
from nlpsec.scenario import L_MIN, P_MAX_DBM_RANGE, XI0_DB_RANGE


def test_paper_defaults_and_units():
    s = Scenario.paper()
    assert s.N == 60
    assert s.p_max == pytest.approx(0.1, rel=1e-12)  # 20 dBm
    assert s.p_avg == pytest.approx(0.05, rel=1e-12)  # P_max / 2
    assert s.xi0 == pytest.approx(1e6, rel=1e-12)  # 60 dB
    assert s.step == 10.0
    assert Scenario.paper(p_avg_dbm=10.0).p_avg == pytest.approx(0.01, rel=1e-12)
    assert Scenario.paper(T=42.0, dt=0.5).N == 84


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("T", 0.0, "T must be > 0"),
        ("T", -1.0, "T must be > 0"),
        ("dt", 0.0, "dt must be > 0"),
        ("H", -5.0, "H must be > 0"),
        ("v_max", 0.0, "v_max must be > 0"),
        ("T", 60.5, "T / dt must be an integer"),
        ("T", math.nan, "T must be finite"),
        ("H", math.inf, "H must be finite"),
        ("eps_bob", 0.0, r"eps_bob must be in the open interval \(0, 0.5\)"),
        ("eps_eve", 1.0, r"eps_eve must be in the open interval \(0, 0.5\)"),
        ("eps_eve", 0.5, r"eps_eve must be in the open interval \(0, 0.5\)"),
        ("eps_bob", 0.999, r"eps_bob must be in the open interval \(0, 0.5\)"),
        ("L", 0.0, "L must be >= 1 channel use"),
        ("L", 0.5, "L must be >= 1 channel use"),
        ("L", -math.inf, "L must be >= 1 channel use"),
        ("L", math.nan, "L must be"),
        ("p_avg_dbm", 21.0, "p_avg_dbm must be <= p_max_dbm"),
        ("p_avg_dbm", -4000.0, "p_avg_dbm must be >= -30 dBm"),
        ("p_max_dbm", math.nan, "p_max_dbm must be finite"),
        ("p_max_dbm", 200.0, r"p_max_dbm must be in \[-30, 60\] dBm"),
        ("xi0_db", -500.0, r"xi0_db must be in \[0, 150\] dB"),
        ("xi0_db", 3100.0, r"xi0_db must be in \[0, 150\] dB"),
        ("xi0_db", "60", "xi0_db must be a real number"),
        ("bob", (0.0,), r"bob must be a pair"),
        ("eve", (1.0, math.nan), r"eve\[1\] must be finite"),
        ("q_start", None, "q_start must be a pair"),
        ("L", True, "L must be a real number"),
    ],
)
def test_validation_names_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        Scenario.paper(**{field: value})


def test_the_ends_of_the_ranges_are_accepted():
    for p_max in P_MAX_DBM_RANGE:
        assert Scenario.paper(p_max_dbm=p_max).p_max_dbm == p_max
    for xi0 in XI0_DB_RANGE:
        assert Scenario.paper(xi0_db=xi0).xi0_db == xi0
    assert Scenario.paper(L=L_MIN).L == L_MIN
    assert Scenario.paper(p_max_dbm=-30.0, p_avg_dbm=-30.0).p_avg_dbm == -30.0


def test_too_few_slots():
    with pytest.raises(ValueError, match="N >= 2"):
        Scenario.paper(T=1.0, dt=1.0, q_end=(200.0, 100.0))


def test_unreachable_end_is_an_infeasible_scenario():
    # 200 m apart, 19 moves of 10 m reach 190 m
    with pytest.raises(InfeasibleScenarioError, match=r"200 m apart .* reach only 190 m"):
        Scenario.paper(T=20.0)
    assert Scenario.paper(T=21.0).N == 21  # exactly at the limit: 20 moves of 10 m
    assert issubclass(InfeasibleScenarioError, ValueError)


@pytest.mark.parametrize("L", [400.0, math.inf])
def test_dict_and_json_round_trip(L):
    s = Scenario.paper(T=42.0, L=L, p_avg_dbm=15.0, bob=(1.0, 2.0))
    assert Scenario.from_dict(s.to_dict()) == s
    text = s.to_json()
    json.loads(text)  # strict JSON: inf is written as "inf"
    assert Scenario.from_json(text) == s


def test_from_dict_rejects_unknown_fields():
    with pytest.raises(ValueError, match="unknown Scenario fields"):
        Scenario.from_dict({"T": 60.0, "altitude": 3})


def test_frozen():
    with pytest.raises(Exception):
        Scenario.paper().T = 3.0
