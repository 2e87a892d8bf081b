"""Closed-loop glideslope guidance with navigation and burn errors, and its Monte Carlo.

The paper plans open loop: every impulse is fixed before the first burn. A glideslope guidance
law as flown re-computes each burn from the state the navigation system measures at that
moment, aiming at the next waypoint of the nominal plan at the next planned time. This module
simulates both, on a truth model that need not be the CW model the guidance uses
(:mod:`glideslope_jax._truth`), and runs thousands of dispersed cases in one jitted vmap.

One run (:mod:`._simulate`) re-targets or executes each burn of the nominal plan in turn.

Both loops of one run draw the same random numbers (common random numbers), so their
difference is the effect of re-targeting alone.

This module gathers the names of the modules that do it, one idea each (each name is
importable from here as before):

- :mod:`._guidance_errors`: the error levels (:class:`GuidanceErrors`) and one run's draws;
- :mod:`._guidance`: the guidance law, burn by burn (measure, re-target, execute);
- :mod:`._simulate`: one closed- or open-loop run on the truth model;
- :mod:`._mc_stats`: the statistics of one loop over the runs;
- :mod:`._montecarlo`: the Monte Carlo and its result;
- :mod:`._plots`: its figures.
"""

from __future__ import annotations

from ._guidance import execute_burn as execute_burn
from ._guidance import measure as measure
from ._guidance import retarget_impulse as retarget_impulse
from ._guidance_errors import DEFAULT_ERRORS as DEFAULT_ERRORS
from ._guidance_errors import NO_ERRORS as NO_ERRORS
from ._guidance_errors import ErrorDraws as ErrorDraws
from ._guidance_errors import GuidanceErrors as GuidanceErrors
from ._guidance_errors import draw_errors as draw_errors
from ._mc_stats import LoopStatistics as LoopStatistics
from ._mc_stats import terminal_statistics as terminal_statistics
from ._montecarlo import _PER_RUN as _PER_RUN
from ._montecarlo import DEFAULT_CHUNK as DEFAULT_CHUNK
from ._montecarlo import MonteCarloResult as MonteCarloResult
from ._montecarlo import _mc_chunk as _mc_chunk
from ._montecarlo import monte_carlo as monte_carlo
from ._plots import _nominal_path as _nominal_path
from ._plots import error_ellipse as error_ellipse
from ._plots import plot_monte_carlo as plot_monte_carlo
from ._simulate import DEFAULT_FOV_SAMPLES as DEFAULT_FOV_SAMPLES
from ._simulate import DEFAULT_STEPS_PER_ARC as DEFAULT_STEPS_PER_ARC
from ._simulate import Run as Run
from ._simulate import _as_key as _as_key
from ._simulate import _as_plan as _as_plan
from ._simulate import _simulate as _simulate
from ._simulate import _simulate_key as _simulate_key
from ._simulate import simulate_closed_loop as simulate_closed_loop
from ._simulate import simulate_open_loop as simulate_open_loop
