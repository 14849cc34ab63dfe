"""Shared fixtures of the harness tests: a tiny scenario (N = 12 slots near Bob) on which
every backend and the certified bound take well under a second. (Not a conftest.py: the
suite's tests import ``conftest`` by name, which a second one here would shadow.)"""

import pytest

from nlpsec import Scenario

#: The paper's radio parameters; the UAV flies 60 m past Bob, so each case is cheap.
TINY = Scenario.paper(T=12.0, q_start=(20.0, 30.0), q_end=(20.0, -30.0))


@pytest.fixture(scope="session")
def tiny_file(tmp_path_factory):
    """A scenario file as a user writes one (``Scenario.to_json``): :data:`TINY`."""
    path = tmp_path_factory.mktemp("scenario") / "tiny.json"
    path.write_text(TINY.to_json())
    return path
