"""nlpsec: UAV secure communication with finite blocklength, solved two ways.

Units everywhere: metres, seconds, watts (see :mod:`nlpsec.scenario`).
"""

from __future__ import annotations

import importlib
import inspect
import logging
import math

from . import trajectories
from ._version import __version__
from .backends import BACKENDS, get_backend
from .certificate import Certificate
from .model import FEAS_TOL, aesr, check_feasible, secrecy_rates
from .scenario import InfeasibleScenarioError, Scenario
from .parallel import auto_workers
from .solution import SOLUTION_PRESENT, STATUSES, Solution, SolverStats, StartResult

# a library logs, it does not print: without this, Python's last-resort handler would
# write the package's warnings to stderr; applications configure handlers themselves
logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "Scenario", "InfeasibleScenarioError", "Solution", "StartResult", "SolverStats", "STATUSES", "SOLUTION_PRESENT",
    "SCHEMES", "BACKENDS", "solve", "aesr", "check_feasible", "secrecy_rates", "FEAS_TOL",
    "Bound", "upper_bound", "Certificate", "__version__",
]

#: Names served from :mod:`nlpsec.relax` on first use: the relaxation's compiled kernels
#: (numba) load only in a process that bounds, never in the NLP's worker processes.
_FROM_RELAX = ("Bound", "upper_bound")


def __getattr__(name: str):
    if name in _FROM_RELAX:
        value = getattr(importlib.import_module(".relax", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    callback=None,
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
        Worker processes for the starts (and the NLP's local search). None (default):
        in this process when there is one start or the job is too small to pay for a
        pool: ``starts * N < nlpsec.parallel.IN_PROCESS_BELOW`` (4096, e.g. up to 68
        starts at N = 60, 6 at N = 600; a new pool costs about 0.8 s to start) or, once
        this process's pool is running from an earlier call, ``starts * N <
        IN_PROCESS_BELOW_STARTED`` (512); else one worker process per CPU, started on
        first use and kept for later calls (:func:`nlpsec.parallel.auto_workers`).
        1: always in this process. k >= 2: always a pool of k processes. The result
        does not depend on ``workers``; pools work from scripts without a main guard,
        stdin, ``python -c``, the REPL and Jupyter (:mod:`nlpsec.parallel`).
    init : Solution or (trajectory [m], power [W]), optional
        A feasible initial point, run as a start of its own; for ``poft`` only its power
        is used. The returned AESR is never below the init's (nor below any feasible
        point the solve saw).
    callback : callable, optional
        ``callback(result)`` with each start's :class:`StartResult` as it finishes
        (in task order when the starts run on worker processes); returning True stops
        the run: the remaining starts are skipped and the best point so far is returned,
        its message saying so (the convention of ``scipy.optimize``).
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
    kwargs = dict(seed=seed, workers=workers, init=init, callback=callback, scheme=scheme, **options)
    if starts is not None:
        kwargs["starts"] = starts
    if scheme == "jtpo":
        return module.solve(scenario, None, **kwargs)
    if scheme == "poft":
        return module.solve(scenario, trajectories.line_segment(scenario), **kwargs)
    # ftp-inf: design for infinite blocklength, evaluate at the finite L
    design = module.solve(scenario.replace(L=math.inf), None, **kwargs)
    return design.evaluated_at(scenario, info={**design.info, "design_aesr_inf": design.aesr})

