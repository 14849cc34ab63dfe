"""nlpsec: UAV secure communication with finite blocklength, solved two ways.

Units everywhere: metres, seconds, watts (see :mod:`nlpsec.scenario`).
"""

from __future__ import annotations

import inspect
import logging
import math
import time

from . import trajectories
from .backends import BACKENDS, get_backend
from .bound import Bound, upper_bound
from .model import aesr, check_feasible, secrecy_rates
from .scenario import InfeasibleScenarioError, Scenario
from .parallel import auto_workers
from .solution import SOLUTION_PRESENT, STATUSES, Solution

# a library logs, it does not print: without this, Python's last-resort handler would
# write the package's warnings to stderr; applications configure handlers themselves
logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "Scenario", "InfeasibleScenarioError", "Solution", "STATUSES", "SOLUTION_PRESENT",
    "SCHEMES", "BACKENDS", "solve", "aesr", "check_feasible", "secrecy_rates",
    "Bound", "upper_bound",
]

__version__ = "0.1.0"

#: jtpo: joint trajectory and power (the paper's proposal);
#: poft: power only, on the line-segment trajectory (:func:`nlpsec.trajectories.line_segment`);
#: ftp-inf: jtpo designed for L = inf, evaluated at the scenario's L.
SCHEMES = ("jtpo", "poft", "ftp-inf")


def solve(
    scenario: Scenario,
    backend: str = "nlp",
    scheme: str = "jtpo",
    *,
    starts: int | None = None,
    seed: int = 0,
    workers: int | None = None,
    init=None,
    **options,
) -> Solution:
    """Maximise the AESR of problem (7) for ``scenario`` with ``backend`` and ``scheme``.

    Parameters
    ----------
    scenario : Scenario
    backend : str
        One of :data:`BACKENDS`.
    scheme : str
        One of :data:`SCHEMES`.
    starts : int, optional
        Number of starts for multi-start backends (backend default if None).
    seed : int
        Seed of the random starts.
    workers : int, optional
        Worker processes for the starts. None (default): in this process when
        ``starts * N < nlpsec.parallel.IN_PROCESS_BELOW`` (2048; e.g. up to 34 starts at
        N = 60) or there is one start, else one process per CPU
        (:func:`nlpsec.parallel.auto_workers`). 1: always in this process. k >= 2:
        always a pool of k processes. The result does not depend on ``workers``; pools
        work from scripts without a main guard, stdin, ``python -c``, the REPL and
        Jupyter (:mod:`nlpsec.parallel`).
    init : Solution or (trajectory [m], power [W]), optional
        A feasible initial point; for ``poft`` only its power is used.
    **options
        Passed to the backend; unknown options are an error.

    Returns
    -------
    Solution
        With ``aesr`` re-evaluated by :func:`nlpsec.model.aesr` at the scenario's own L,
        on a point that passed :func:`nlpsec.model.check_feasible`.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a nlpsec.Scenario, got {type(scenario).__name__}")
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; valid schemes are {list(SCHEMES)}")
    module = get_backend(backend)
    if workers is None:
        n_starts = starts if starts is not None else inspect.signature(module.solve).parameters["starts"].default
        if isinstance(n_starts, int) and not isinstance(n_starts, bool):  # else the backend says what is wrong
            workers = auto_workers(n_starts, scenario.N)
    kwargs = dict(seed=seed, workers=workers, init=init, **options)
    if starts is not None:
        kwargs["starts"] = starts
    t0 = time.perf_counter()
    if scheme == "jtpo":
        sol = module.solve(scenario, None, **kwargs)
    elif scheme == "poft":
        sol = module.solve(scenario, trajectories.line_segment(scenario), **kwargs)
    else:  # ftp-inf: design for infinite blocklength, evaluate at the finite L
        design = module.solve(scenario.replace(L=math.inf), None, **kwargs)
        if design.trajectory is None:
            sol = design
            sol.scenario = scenario
        else:
            sol = Solution.from_design(
                scenario, design.trajectory, design.power, status=design.status,
                message=design.message, backend=design.backend, scheme="",
                iterations=design.iterations, starts=design.starts, history=design.history,
                n_local_optima=design.n_local_optima, best_hits=design.best_hits,
                info={**design.info, "design_aesr_inf": design.aesr},
            )
    sol.scheme = scheme
    sol.backend = backend
    sol.wall_time = time.perf_counter() - t0
    return sol
