"""Stage IV: the global optimisation (energy, LM / Adam solvers, batch and causal drivers).

The names below are loaded on first use (PEP 562), so that importing a light submodule such as
``glamr_core.optimizer.config`` (the configuration tree does, and with it the bag player and the
recorder) does not load torch and the solvers.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "BatchInit": "config",
    "BatchSolution": "batch",
    "PersonSolution": "batch",
    "SequenceInput": "batch",
    "frame_inputs": "batch",
    "initialise": "batch",
    "initialise_causal": "batch",
    "solve_batch": "batch",
    "CausalOptimizer": "causal",
    "CommittedFrame": "causal",
    "CommittedPerson": "causal",
    "PersonFrameInput": "causal",
    "CausalConfig": "config",
    "EnergyWeights": "config",
    "SolverConfig": "config",
    "SPHERE_JOINTS": "problem",
    "SPHERE_RADII": "problem",
    "PersonSeries": "problem",
    "SolveStats": "solver",
}

__all__ = [
    "SPHERE_JOINTS",
    "SPHERE_RADII",
    "BatchInit",
    "BatchSolution",
    "CausalConfig",
    "CausalOptimizer",
    "CommittedFrame",
    "CommittedPerson",
    "EnergyWeights",
    "PersonFrameInput",
    "PersonSeries",
    "PersonSolution",
    "SequenceInput",
    "SolveStats",
    "SolverConfig",
    "frame_inputs",
    "initialise",
    "initialise_causal",
    "solve_batch",
]
assert sorted(__all__) == sorted(_EXPORTS)

if TYPE_CHECKING:
    from glamr_core.optimizer.batch import (
        BatchSolution,
        PersonSolution,
        SequenceInput,
        frame_inputs,
        initialise,
        initialise_causal,
        solve_batch,
    )
    from glamr_core.optimizer.causal import (
        CausalOptimizer,
        CommittedFrame,
        CommittedPerson,
        PersonFrameInput,
    )
    from glamr_core.optimizer.config import BatchInit, CausalConfig, EnergyWeights, SolverConfig
    from glamr_core.optimizer.problem import SPHERE_JOINTS, SPHERE_RADII, PersonSeries
    from glamr_core.optimizer.solver import SolveStats


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value
