"""Solver backends, registered by name.

Each backend is a module with a function
``solve(scenario, scheme_trajectory=None, *, scheme, starts, seed, workers, init, callback,
**options) -> Solution`` that maximises the AESR of problem (7) for ``scenario`` and
returns a complete Solution; when ``scheme_trajectory`` is given, the trajectory is fixed
and only the power is optimised. The multi-start, the init and the choice of the best point
are :func:`nlpsec.multistart.solve`'s: a backend's ``solve`` checks its options and hands
over, and the backend provides ``run_start`` (one start) and optionally ``refine`` (see
:mod:`nlpsec.multistart`).
Modules are imported on first use, so CasADi and CVXPY load only with their backend.
A new backend adds one line to :data:`BACKENDS`.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["BACKENDS", "get_backend"]

#: backend name -> module implementing it
BACKENDS: dict[str, str] = {
    "nlp": "nlpsec.backends.nlp",
    "sca": "nlpsec.backends.sca",
    "global": "nlpsec.backends.globalopt",
}


def get_backend(name: str) -> ModuleType:
    """The module of backend ``name``; unknown names list the valid ones."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; valid backends are {sorted(BACKENDS)}")
    return importlib.import_module(BACKENDS[name])
