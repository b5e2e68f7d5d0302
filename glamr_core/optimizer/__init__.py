"""Stage IV: the global optimisation (energy, LM / Adam solvers, batch and causal drivers)."""

from glamr_core.optimizer.batch import (
    BatchInit,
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
from glamr_core.optimizer.config import CausalConfig, EnergyWeights, SolverConfig
from glamr_core.optimizer.problem import SPHERE_JOINTS, SPHERE_RADII, PersonSeries
from glamr_core.optimizer.solver import SolveStats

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
