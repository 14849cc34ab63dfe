"""Solver backends, registered by name.

Each backend is a module with a function
``solve(scenario, scheme_trajectory=None, *, starts, seed, workers, init, **options)
-> Solution`` that maximises the AESR of problem (7) for ``scenario``; when
``scheme_trajectory`` is given, the trajectory is fixed and only the power is optimised.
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
