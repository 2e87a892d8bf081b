"""Trade studies: fuel against transfer time and against the number of impulses, batched."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._batch import plan_batch, stack_scenarios
from ._pipeline import SolverConfig
from ._plots import plot_trade as plot_trade  # moved to the plotting module; the old name
from ._profile import is_approach
from ._results import RESULTS
from ._scenario import Scenario, line


class TradeResult(NamedTuple):
    """Fuel of the best plan over a sweep (NumPy arrays).

    Attributes:
        durations: (K,) transfer times tried [s]. fuel_vs_T: (K,) best total dv [m/s] with N
            impulses (NaN where no feasible plan). status_T: (K,) result codes.
        impulses: (M,) values of N tried. fuel_vs_N: (M,) best total dv [m/s] at the
            scenario's own duration. status_N: (M,).
        pareto: (K,) bool, duration is on the fuel-time Pareto front (no shorter duration
            needs less fuel).
        N: the N of the duration sweep.
    """

    durations: np.ndarray
    fuel_vs_T: np.ndarray
    status_T: np.ndarray
    impulses: np.ndarray
    fuel_vs_N: np.ndarray
    status_N: np.ndarray
    pareto: np.ndarray
    N: int

    def to_dict(self):
        f = lambda a: [None if not np.isfinite(x) else float(x) for x in a]  # noqa: E731
        return {
            "N": self.N, "durations_s": f(self.durations), "fuel_vs_T_mps": f(self.fuel_vs_T),
            "status_T": [RESULTS(int(s)).name for s in self.status_T], "pareto": [bool(p) for p in self.pareto],
            "impulses": [int(n) for n in self.impulses], "fuel_vs_N_mps": f(self.fuel_vs_N),
            "status_N": [RESULTS(int(s)).name for s in self.status_N],
        }  # fmt: skip

    def table(self) -> str:
        lines = [f"fuel against transfer time (N = {self.N})", "     T [s]   total dv [m/s]  Pareto"]
        for T, f, p in zip(self.durations, self.fuel_vs_T, self.pareto):
            lines.append(f"  {T:9.1f}   {f:14.5f}  {'*' if p else ''}")
        lines.append("fuel against the number of impulses")
        lines.append("     N   total dv [m/s]")
        for n, f in zip(self.impulses, self.fuel_vs_N):
            lines.append(f"  {n:4d}   {f:14.5f}")
        return "\n".join(lines)


def duration_range(scn: Scenario, span=(0.5, 2.0)):
    """Reachable durations around the scenario's own [s]: span x T, clipped to MODEL.md 3."""
    _, rho_T, rd0, rdT = (np.asarray(x) for x in line(scn))
    T = float(scn.duration)
    lo, hi = span[0] * T, span[1] * T
    lim = float(rho_T / rd0)
    if is_approach(rd0, rdT):
        lo = max(lo, 1.02 * lim)
    else:
        hi = min(hi, 0.98 * lim)
    return lo, hi


def pareto_front(durations, fuel):
    """(K,) bool: no shorter-or-equal duration reaches less-or-equal fuel (NaN never on it)."""
    order = np.argsort(durations)
    mask = np.zeros(len(durations), bool)
    best = np.inf
    for i in order:
        if np.isfinite(fuel[i]) and fuel[i] < best:
            mask[i] = True
            best = fuel[i]
    return mask


def trade_buckets(Ns):
    """The slot counts a trade over ``Ns`` plans with: N = 2 alone, every other N in one."""
    return (2, max(3, int(max(Ns))))


def trade_study(
    scn: Scenario, N: int = 6, *, n_durations: int = 16, impulses=(4, 5, 6, 7, 8), config: SolverConfig | None = None,
    method: str = "optimize", progress=None,
) -> TradeResult:  # fmt: skip
    """Plan the scenario over a sweep of durations and of N, in one batch.

    The rows of every N share one mixed-N program of the batch planner (ghost slots up to
    the largest N; N = 2 has its own), so a trade over N costs about as much to compile as
    one plan: its handful of rows cost less to plan in the largest N's slots than a second
    compile. A row's random Newton starts are drawn for those slots, so a row can end in
    another local optimum than :func:`glideslope_jax.plan` of its own N (as in a mixed
    :func:`glideslope_jax.plan_batch`).

    ``progress``: a tqdm bar on stderr over the rows (default: when stderr is a terminal).

    >>> import jax; jax.config.update("jax_enable_x64", True)
    >>> from glideslope_jax import paper_approach
    >>> r = trade_study(paper_approach(), 6, n_durations=4, impulses=(6,), method="search")
    >>> r.fuel_vs_T.shape
    (4,)
    """
    lo, hi = duration_range(scn)
    Ts = np.linspace(lo, hi, n_durations)
    impulses = [int(n) for n in impulses]
    rows = [scn._replace(duration=scn.duration * 0 + T) for T in Ts] + [scn] * len(impulses)
    Ns = np.array([int(N)] * len(Ts) + impulses)
    # Small chunks: each bucket holds a handful of rows, and a chunk is padded to its size.
    b = plan_batch(stack_scenarios(rows), Ns, method=method, config=config, chunk=8, progress=progress,
                   buckets=trade_buckets(Ns))  # fmt: skip
    ok = b.status == RESULTS.ok
    fuel_T = np.where(ok, b.best.total_dv, np.nan)[: len(Ts)]
    stat_N = [int(x) for x in b.status[len(Ts) :]]
    fuel_N = [float(x) for x in np.where(ok, b.best.total_dv, np.nan)[len(Ts) :]]
    status_T = b.status[: len(Ts)]
    return TradeResult(Ts, fuel_T, status_T, np.asarray(impulses), np.asarray(fuel_N), np.asarray(stat_N),
                       pareto_front(Ts, fuel_T), int(N))  # fmt: skip
