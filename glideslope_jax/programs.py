"""The compiled programs behind the public entry points, under public names
(``glideslope_jax.programs``: kept out of the top-level namespace).

For benchmarks that time their tracing and compilation apart (``jit(...).lower(...)
.compile()``, ``benchmarks/bench_compile.py``): ``evaluate_jit`` is what
:func:`glideslope_jax.evaluate` runs inside a trace (on concrete values it runs the same
arithmetic as two programs compiled together), ``solve_beta_jit`` :func:`glideslope_jax.solve_beta`,
``refine_logmap_jit`` and ``optimize_jit`` the (a, n) refinement and the Adam times,
``grid_jit(N, enforce_bounds, chunk, fov_samples, mesh)`` :func:`glideslope_jax.grid_search`'s
search as one program (on one device it runs as three compiled together,
:func:`glideslope_jax.grid_program`), ``grid_steps(N, enforce_bounds, chunk, fov_samples,
mesh)`` those three traceable steps (head, candidates, select; ``benchmarks/grid_programs.py``),
``single_planner(N, config, optimize)`` the stages :func:`glideslope_jax.plan` runs, as one
one-row program (``plan()`` itself runs them as two, before and from the Newton stage,
compiled together with the third: ``glideslope_jax._jit.compile_chain``),
``single_finisher(N, config)`` the program it runs after them (the field-of-view finish of
the Plans it reports), and ``plan_core`` the traced pipeline of both. ``plan_prefix(scn, key,
N, config, optimize)`` the stages before the Newton stage, ``pool_inputs(scns, prefix, real)``
and ``newton_pool(inputs, N, newton, fov_samples)`` the batch planners' Newton stage over a
block of rows (``benchmarks/pool_lanes.py``), with ``LANE_PAD`` idle lanes after its own.
``ONE_MODULE``: the XLA option ``grid_search``'s programs add to COMPILER_OPTIONS, and
``LIGHT_OPTIMISER`` the one its head and its choice add (LLVM's O1 pipeline). Their
arguments (some static, some keyword-only) may change; call the functions themselves for
anything else.
"""

from __future__ import annotations

from ._executor import newton_pool as newton_pool
from ._executor import pool_inputs as pool_inputs
from ._jit import LIGHT_OPTIMISER as LIGHT_OPTIMISER
from ._jit import ONE_MODULE as ONE_MODULE
from ._lane_pool import LANE_PAD as LANE_PAD
from ._optimize import _optimize_jit as optimize_jit
from ._pipeline import _plan_core as plan_core
from ._pipeline import _plan_prefix as plan_prefix
from ._pipeline import _single_finisher as single_finisher
from ._pipeline import _single_planner as single_planner
from ._plan import _evaluate_jit as evaluate_jit
from ._profile import _solve_beta_jit as solve_beta_jit
from ._refine import _refine_logmap_jit as refine_logmap_jit
from ._search import _grid_steps as grid_steps
from ._search import grid_jit as grid_jit

__all__ = [
    "LANE_PAD",
    "LIGHT_OPTIMISER",
    "ONE_MODULE",
    "evaluate_jit",
    "grid_jit",
    "grid_steps",
    "newton_pool",
    "optimize_jit",
    "plan_core",
    "plan_prefix",
    "pool_inputs",
    "refine_logmap_jit",
    "single_finisher",
    "single_planner",
    "solve_beta_jit",
]
