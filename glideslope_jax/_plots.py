"""Figures of a Monte Carlo (:func:`glideslope_jax.monte_carlo`) and of a trade study
(:func:`glideslope_jax.trade_study`), written as PNG files.

Plotting only: every number drawn comes from the result it is given. matplotlib is imported
lazily and used through its object-oriented API (a :class:`matplotlib.figure.Figure` per
file, saved with ``fig.savefig``): no pyplot state and no backend switch, so writing figures
never disturbs a notebook's or a user's own plotting. The paper's figures and the views of a
:class:`glideslope_jax.PlanResult` are in :mod:`._figures`.
"""

from __future__ import annotations

import math
import os

import jax.numpy as jnp
import numpy as np

from ._jit import jit
from ._scenario import dynamics


def _figure(figsize):
    """A figure of pyplot's default size and resolution rules, outside pyplot."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def error_ellipse(cov2, k=3.0, points=181):
    """Points (points, 2) of the k-sigma ellipse {e : e^T C^-1 e = k^2} of a 2x2 covariance C."""
    w, V = np.linalg.eigh(np.asarray(cov2, float))
    t = np.linspace(0.0, 2.0 * np.pi, points)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (V @ (k * np.sqrt(np.maximum(w, 0.0))[:, None] * circle)).T


def _coast(scn, times, positions, v_plus, samples):
    # Each arc's coasting positions at `samples` equal steps, both ends included: one
    # program, where eager operations compiled one by one (about 125 small compiles, 3.4 s
    # of XLA, in write_figures' first call).
    dts = jnp.diff(times)
    tau = dts[:, None] * jnp.linspace(0.0, 1.0, samples, dtype=dts.dtype)[None, :]
    r = dynamics(scn).state(times[:-1, None], tau, positions[:-1, None, :], v_plus[:-1, None, :])[0]
    return times[:-1, None] + tau, r


_coast_jit = jit(_coast, fast_compile=True, static_argnums=(4,), cache_key=())


def coasting_path(scn, plan, samples):
    """The coasting trajectory of a plan, by closed-form propagation along each arc (CW, or
    Yamanaka-Ankersen for an eccentric target), as NumPy arrays.

    Args:
        scn: the scenario (its dynamics). plan: an evaluated :class:`glideslope_jax.Plan`
            (N impulses). samples: static points per arc, both ends included.

    Returns:
        t (M, samples) [s] and r (M, samples, 3) [m], M = N - 1 arcs.
    """
    times = jnp.asarray(plan.times)
    t, r = _coast_jit(
        scn, times, jnp.asarray(plan.positions, times.dtype), jnp.asarray(plan.v_plus, times.dtype), samples
    )
    return np.asarray(t), np.asarray(r)


def _nominal_path(scn, plan, samples):
    """(M * samples, 3) positions along the nominal trajectory of the planner's model (numpy)."""
    return coasting_path(scn, plan, samples)[1].reshape(-1, 3)


def plot_monte_carlo(result, out_dir, *, max_trajectories=50, prefix="montecarlo"):
    """Write three PNGs of a :class:`glideslope_jax.MonteCarloResult` (matplotlib).

    - ``{prefix}_trajectories.png``: x-z true trajectories of up to ``max_trajectories`` runs,
      closed and open loop, with the ideal line, the waypoints, the nominal CW trajectory and
      the field-of-view cone. x (V-bar) is horizontal; z (R-bar, toward the Earth) is plotted
      downward, so "up" on the page is away from the Earth.
    - ``{prefix}_terminal_error.png``: x-z terminal position error of every run with its
      3-sigma ellipse, closed and open loop.
    - ``{prefix}_fuel.png``: histogram of the fuel of the runs, both loops, nominal marked.

    Returns:
        dict name -> path of the files written.
    """
    os.makedirs(out_dir, exist_ok=True)
    tag = f"{result.runs} runs, {result.truth} truth"
    paths = {
        "trajectories": os.path.join(out_dir, f"{prefix}_trajectories.png"),
        "terminal_error": os.path.join(out_dir, f"{prefix}_terminal_error.png"),
        "fuel": os.path.join(out_dir, f"{prefix}_fuel.png"),
    }
    _mc_trajectories(result, max_trajectories, tag).savefig(paths["trajectories"], dpi=130)
    _mc_terminal_error(result, tag).savefig(paths["terminal_error"], dpi=130)
    _mc_fuel(result, tag).savefig(paths["fuel"], dpi=130)
    return paths


def _mc_trajectories(result, max_trajectories, tag):
    scn, plan = result.scenario, result.nominal
    fig = _figure((9, 5.5))
    ax = fig.subplots()
    k = min(max_trajectories, result.trajectories_closed.shape[0])
    for i in range(k):
        tr = result.trajectories_open[i].reshape(-1, 3)
        ax.plot(
            tr[:, 0], tr[:, 2], color="tab:red", lw=0.6, alpha=0.35, label="open loop (dispersed)" if i == 0 else None
        )
    for i in range(k):
        tr = result.trajectories_closed[i].reshape(-1, 3)
        ax.plot(
            tr[:, 0],
            tr[:, 2],
            color="tab:blue",
            lw=0.6,
            alpha=0.45,
            label="closed loop (dispersed)" if i == 0 else None,
        )
    r0, rT = np.asarray(scn.r0), np.asarray(scn.rT)
    ax.plot([r0[0], rT[0]], [r0[2], rT[2]], "k--", lw=1.2, label="ideal glideslope line")
    nom = _nominal_path(scn, plan, 64)
    ax.plot(nom[:, 0], nom[:, 2], color="k", lw=1.0, alpha=0.8, label="nominal plan (CW)")
    wp = np.asarray(plan.positions)
    ax.plot(wp[:, 0], wp[:, 2], "ko", ms=5, mfc="w", label="waypoints (nominal burns)")
    ax.plot([0], [0], marker="*", color="k", ms=10, ls="none", label="target")
    if np.isfinite(float(scn.fov)):
        A = math.atan2(float(scn.axis[2]), float(scn.axis[0]))
        reach = 1.05 * max(np.abs(wp).max(), 1.0)
        for s in (-1, 1):
            a = A + s * 0.5 * float(scn.fov)
            ax.plot([0, reach * math.cos(a)], [0, reach * math.sin(a)], color="tab:green", lw=0.9, ls=":",
                    label=f"FOV cone ({math.degrees(float(scn.fov)):.0f} deg)" if s < 0 else None)  # fmt: skip
    ax.invert_yaxis()
    ax.set_xlabel("x, along-track (V-bar) [m]")
    ax.set_ylabel("z, radial toward Earth (R-bar) [m]  (plotted downward)")
    ax.set_title(f"Dispersed glideslope approaches, first {k} of {tag}")
    ax.grid(alpha=0.3)
    # Below the axes, not loc="best": the dispersed runs fill the plot, and matplotlib's
    # search for the emptiest corner over thousands of their points takes seconds.
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3)
    fig.tight_layout()
    return fig


def _mc_terminal_error(result, tag):
    fig = _figure((11, 5))
    axes = fig.subplots(1, 2)
    loops = (
        (axes[0], result.closed_loop, "closed loop", "tab:blue"),
        (axes[1], result.open_loop, "open loop", "tab:red"),
    )
    for ax, st, name, col in loops:
        e = st.pos_error
        ax.plot(e[:, 0], e[:, 2], ".", ms=1.5, color=col, alpha=0.4, label=f"runs ({e.shape[0]})")
        ell = error_ellipse(st.pos_cov[np.ix_([0, 2], [0, 2])]) + st.pos_mean[[0, 2]]
        ax.plot(ell[:, 0], ell[:, 1], "k-", lw=1.2, label="3-sigma ellipse")
        ax.plot(*st.pos_mean[[0, 2]], "k+", ms=10, label="mean")
        ax.invert_yaxis()
        ax.set_xlabel("x error, along-track [m]")
        ax.set_ylabel("z error, radial toward Earth [m]  (plotted downward)")
        ax.set_title(f"{name}: terminal position error\n3-sigma x {st.pos_3sigma[0]:.3g} m, z {st.pos_3sigma[2]:.3g} m")
        ax.grid(alpha=0.3)
        # A fixed corner (not "best", a search over every run's point): the runs cluster
        # around the mean, inside the ellipse.
        ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
    fig.suptitle(f"Terminal position error at the last burn ({tag})")
    fig.tight_layout()
    return fig


def _mc_fuel(result, tag):
    cl, ol, plan = result.closed_loop, result.open_loop, result.nominal
    fig = _figure((8, 4.5))
    ax = fig.subplots()
    lo = min(cl.fuel.min(), ol.fuel.min())
    hi = max(cl.fuel.max(), ol.fuel.max())
    bins = np.linspace(lo, hi if hi > lo else lo + 1e-6, 60)
    ax.hist(cl.fuel, bins=bins, alpha=0.6, color="tab:blue", label=f"closed loop, mean {cl.fuel_mean:.4f} m/s")
    ax.hist(ol.fuel, bins=bins, alpha=0.6, color="tab:red", label=f"open loop, mean {ol.fuel_mean:.4f} m/s")
    ax.axvline(float(plan.total_dv), color="k", ls="--", label=f"nominal plan {float(plan.total_dv):.4f} m/s")
    ax.set_xlabel("fuel, sum of |dv| [m/s]")
    ax.set_ylabel("runs")
    ax.set_title(f"Fuel ({tag})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_trade(res, out_dir) -> list:
    """Write trade_T.png (fuel against T with the Pareto front) and trade_N.png of a
    :class:`glideslope_jax.TradeResult`; returns the file names."""

    def one(name, x, y, style, label, xlabel, *, title, extra=None):
        fig = _figure((6.4, 4.2))
        ax = fig.subplots()
        ax.plot(x, y, "o-", color=style, label=label)
        if extra is not None:
            extra(ax)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("total Δv [m/s]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(f"{out_dir}/{name}", dpi=120)

    def pareto(ax):
        ax.plot(res.durations[res.pareto], res.fuel_vs_T[res.pareto], "s", color="C3", label="Pareto front")

    one("trade_T.png", res.durations, res.fuel_vs_T, "0.6", f"best plan, N = {res.N}", "transfer time T [s]",
        title="Fuel against transfer time", extra=pareto)  # fmt: skip
    one("trade_N.png", res.impulses, res.fuel_vs_N, "C0", "best plan at the scenario's T", "number of impulses N",
        title="Fuel against the number of impulses")  # fmt: skip
    return ["trade_T.png", "trade_N.png"]
