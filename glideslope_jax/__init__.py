"""glideslope_jax: a JAX differentiable solver for multi-impulse glideslope rendezvous guidance.

After Liang, Luo & Tang, "Glideslope Guidance Algorithm for Close Range Rendezvous of
Spacecraft" (2009). Enable float64 yourself (``jax.config.update("jax_enable_x64", True)``);
the library never switches it on for you.
"""

from importlib import metadata as _metadata

from ._batch import BUCKETS as BUCKETS
from ._batch import POOL_ROWS as POOL_ROWS
from ._batch import BatchResult as BatchResult
from ._batch import evaluate_batch as evaluate_batch
from ._batch import plan_batch as plan_batch
from ._batch import stack_scenarios as stack_scenarios
from ._batch import trim_plan as trim_plan
from ._candidates import evaluate_candidates as evaluate_candidates
from ._cases import PAPER_T as PAPER_T
from ._cases import TABLE1 as TABLE1
from ._cases import paper_approach as paper_approach
from ._cases import paper_departure as paper_departure
from ._cli_common import split_host_devices as split_host_devices
from ._cw import CW as CW
from ._cw import cw_blocks as cw_blocks
from ._cw import cw_position as cw_position
from ._cw import cw_propagate as cw_propagate
from ._cw import cw_stm as cw_stm
from ._cw import cw_target as cw_target
from ._cw import mean_motion as mean_motion
from ._cw import sincos as sincos
from ._executable_cache import enable_executable_cache as enable_executable_cache
from ._executable_cache import executable_cache_dir as executable_cache_dir
from ._executor import summarize as summarize
from ._figures import FIG3_CASES as FIG3_CASES
from ._figures import trajectory as trajectory
from ._figures import write_figures as write_figures
from ._fov import arc_fov_humps as arc_fov_humps
from ._fov import arc_fov_max as arc_fov_max
from ._fov import los_angle as los_angle
from ._fov import point_angle as point_angle
from ._guidance_errors import DEFAULT_ERRORS as DEFAULT_ERRORS
from ._guidance_errors import NO_ERRORS as NO_ERRORS
from ._guidance_errors import GuidanceErrors as GuidanceErrors
from ._io import scenario_from_dict as scenario_from_dict
from ._jit import COMPILER_OPTIONS as COMPILER_OPTIONS
from ._jit import FAST_COMPILE_OPTIONS as FAST_COMPILE_OPTIONS
from ._kepler import true_anomaly as true_anomaly
from ._mc_report import format_summary as format_summary
from ._montecarlo import MonteCarloResult as MonteCarloResult
from ._montecarlo import monte_carlo as monte_carlo
from ._newton import Multipliers as Multipliers
from ._newton import NewtonConfig as NewtonConfig
from ._newton import NewtonResult as NewtonResult
from ._newton import newton_times as newton_times
from ._optimize import optimize_times as optimize_times
from ._orbit import TargetOrbit as TargetOrbit
from ._pipeline import ADAM_CONFIG as ADAM_CONFIG
from ._pipeline import PAPER_CONFIG as PAPER_CONFIG
from ._pipeline import STAGES as STAGES
from ._pipeline import PlanResult as PlanResult
from ._pipeline import SolverConfig as SolverConfig
from ._pipeline import plan as plan
from ._plan import FOV_SAMPLES as FOV_SAMPLES
from ._plan import Plan as Plan
from ._plan import evaluate as evaluate
from ._plan import evaluate_on_table as evaluate_on_table
from ._plan import plan_table as plan_table
from ._plan import scenario_beta as scenario_beta
from ._plots import plot_monte_carlo as plot_monte_carlo
from ._profile import linear_transfer_time as linear_transfer_time
from ._profile import reachable as reachable
from ._profile import rhodot as rhodot
from ._profile import solve_beta as solve_beta
from ._profile import transfer_time as transfer_time
from ._profile_table import PROFILE_NODES as PROFILE_NODES
from ._profile_table import ProfileTable as ProfileTable
from ._profile_table import profile_table as profile_table
from ._profile_table import rho_at_times as rho_at_times
from ._profile_table import sigma_at as sigma_at
from ._refine import RefineResult as RefineResult
from ._refine import constraint_penalty as constraint_penalty
from ._refine import refine_logmap as refine_logmap
from ._refine import smooth_max as smooth_max
from ._results import RESULTS as RESULTS
from ._results import GlideslopeError as GlideslopeError
from ._sampling import sample_scenarios as sample_scenarios
from ._scenario import Scenario as Scenario
from ._scenario import line as line
from ._search import PAPER_A as PAPER_A
from ._search import PAPER_N as PAPER_N
from ._search import GridResult as GridResult
from ._search import grid_devices as grid_devices
from ._search import grid_program as grid_program
from ._search import grid_search as grid_search
from ._sharding import device_mesh as device_mesh
from ._simulate import simulate_closed_loop as simulate_closed_loop
from ._simulate import simulate_open_loop as simulate_open_loop
from ._time_constraints import time_constraints as time_constraints
from ._timing import equal_times as equal_times
from ._timing import logmap_n_bound as logmap_n_bound
from ._timing import logmap_times as logmap_times
from ._timing import logmap_valid as logmap_valid
from ._trade import TradeResult as TradeResult
from ._trade import trade_study as trade_study
from ._truth import propagate_truth as propagate_truth
from ._ya import YA as YA
from ._ya import ya_stm as ya_stm

try:  # the installed distribution's version (pyproject.toml's), not a second copy of it
    __version__ = _metadata.version("glideslope_jax")
except _metadata.PackageNotFoundError:  # a source tree imported without being installed
    __version__ = "0.0.0+unknown"
