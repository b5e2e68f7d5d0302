"""`glamr bench-pipeline` with stage IV as it was before the issue-5 fix (the "before" of
docs/results/bench_pipeline_issue5_before.md): E_reg compares the roots with stage III's raw psi
(energy.well_formed_psi replaced by the identity) and the batch LM stops after 15 iterations.

    .venv/bin/python scripts/bench_pipeline_pre_issue5.py --frames 600 --out OUT
"""

from __future__ import annotations

import sys
from typing import Any

import glamr_core.optimizer.energy as energy
import glamr_core.pipeline as pl
from glamr_core.bench.pipeline import main
from glamr_core.optimizer.config import SolverConfig

_solve_batch = pl.solve_batch


def _old_solve_batch(seq: Any, weights: Any = None, solver: Any = None, optimise: bool = True
                     ) -> Any:  # fmt: skip
    if solver is not None and solver == pl.PipelineConfig().batch_solver:
        solver = SolverConfig()  # the old PipelineConfig.batch_solver default (15 iterations)
    return _solve_batch(seq, weights, solver, optimise)


if __name__ == "__main__":
    energy.well_formed_psi = lambda psi: psi
    pl.solve_batch = _old_solve_batch
    sys.exit(main(sys.argv[1:]))
