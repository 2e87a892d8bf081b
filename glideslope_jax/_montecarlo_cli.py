"""``glideslope montecarlo``: closed- vs open-loop Monte Carlo of a scenario file.

    glideslope montecarlo SCENARIO.json --runs 10000 --seed 0 --out DIR \\
        [--nav-pos-sigma M] [--nav-vel-sigma M_PER_S] [--burn-scale-sigma FRACTION] \\
        [--burn-point-sigma-deg DEG] [--truth {cw,nonlinear}]

Scenario file (JSON): r0, v0, rT, vT (m, m/s, LVLH: x V-bar, z R-bar toward the Earth);
altitude (m, default 400000) or mean_motion (rad/s), or an eccentric target {eccentricity,
semi_major_axis | perigee_altitude, true_anomaly_deg}; duration (s, default the b = 1 time);
impulses (N, default 6); constraints {fov_deg, fov_margin_deg, min_gap, max_dv,
axis_angle_deg}; firing: "equal" | "search" | "optimize" | {"logmap": {"a": .., "n": ..}} |
{"times": [...]}; and optionally errors {nav_pos_sigma, nav_vel_sigma, burn_scale_sigma,
burn_point_sigma_deg}, which the command-line options override (unset ones take
:data:`DEFAULT_ERRORS`). With fov_margin_deg the nominal is planned inside the tightened
cone and the runs' P(leave FOV) is counted against the real one.

Exit codes: 0 done, 2 bad input (the message names the field).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from ._cli_common import UsageError
from ._mc_report import _target_line as _target_line
from ._mc_report import format_summary as format_summary
from ._mc_report import nominal_fov_margin as nominal_fov_margin

ERROR_KEYS = ("nav_pos_sigma", "nav_vel_sigma", "burn_scale_sigma", "burn_point_sigma_deg")


InputError = UsageError
"""A scenario-file or option error; the message starts with the offending field (the
commands' one error class, :class:`glideslope_jax._cli_common.UsageError`, by its old name)."""


_EPILOG = """\
examples:
  glideslope montecarlo approach.json --runs 10000 --seed 0 --out mc
  glideslope montecarlo approach.json --runs 2000 --truth cw --nav-pos-sigma 5 \\
      --burn-point-sigma-deg 0.5 --out mc_cw
"""


def add_parser(subparsers):
    """Add the ``montecarlo`` subcommand to an argparse subparsers object; returns its parser.

    The parser's ``func`` default is :func:`run`, which takes the parsed args and returns an
    exit code.
    """
    from ._guidance_errors import DEFAULT_ERRORS
    from ._montecarlo import DEFAULT_CHUNK
    from ._simulate import DEFAULT_FOV_SAMPLES, DEFAULT_STEPS_PER_ARC

    e = DEFAULT_ERRORS
    p = subparsers.add_parser(
        "montecarlo",
        help="closed- vs open-loop Monte Carlo with navigation and burn errors",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_EPILOG,
        description=f"""\
Fly the scenario's nominal glideslope plan many times with navigation and burn-execution
errors: re-targeting each burn from the measured state (closed loop) and flying the
nominal impulses blind (open loop). Prints terminal-error, fuel and field-of-view
statistics to stdout and writes PNGs and summary.json to --out.

Scenario file (JSON): as for "glideslope plan" (r0, v0, rT, vT in m, m/s; altitude,
mean_motion or an eccentric target; duration; impulses; constraints; firing, default "equal"), and optionally
errors {{nav_pos_sigma, nav_vel_sigma, burn_scale_sigma, burn_point_sigma_deg}}.
With constraints.fov_margin_deg the nominal is planned inside the cone of half-angle
fov_deg / 2 - fov_margin_deg, and P(leave FOV) is counted against the real cone.
Each error level is the command-line option if given, else the file's errors entry,
else the default: {e.nav_pos_sigma:g} m and {e.nav_vel_sigma:g} m/s navigation per axis, \
{100 * e.burn_scale_sigma:g} % burn scale, {e.burn_point_sigma_deg:g} deg
burn pointing (all 1-sigma, Gaussian). Exit codes: 0 done, 2 bad input.""",
    )
    p.add_argument("scenario", help="scenario JSON file (format above)")
    p.add_argument("--runs", type=int, default=10000, help="number of Monte Carlo runs, >= 1 (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the PRNG that draws the errors, any integer (default: %(default)s)")  # fmt: skip
    p.add_argument("--out", default="montecarlo_out", metavar="DIR",
                   help="output folder for the PNGs and summary.json, created if missing (default: %(default)s)")  # fmt: skip
    p.add_argument("--nav-pos-sigma", type=float, metavar="M",
                   help=f"navigation position error, 1-sigma per axis [m] (default: the file's errors, "
                        f"else {e.nav_pos_sigma:g} m)")  # fmt: skip
    p.add_argument("--nav-vel-sigma", type=float, metavar="M_PER_S",
                   help=f"navigation velocity error, 1-sigma per axis [m/s] (default: the file's errors, "
                        f"else {e.nav_vel_sigma:g} m/s)")  # fmt: skip
    p.add_argument("--burn-scale-sigma", type=float, metavar="FRACTION",
                   help=f"burn magnitude scale error, 1-sigma, as a fraction of each impulse (default: the "
                        f"file's errors, else {e.burn_scale_sigma:g}, that is {100 * e.burn_scale_sigma:g} %%)")  # fmt: skip
    p.add_argument("--burn-point-sigma-deg", type=float, metavar="DEG",
                   help=f"burn pointing error, 1-sigma [deg] (default: the file's errors, "
                        f"else {e.burn_point_sigma_deg:g} deg)")  # fmt: skip
    p.add_argument("--truth", choices=("cw", "nonlinear"), default="nonlinear",
                   help="truth dynamics the runs fly on: nonlinear = the exact relative motion of two "
                        "bodies (RK4), cw = the planner's linear model (Clohessy-Wiltshire, or "
                        "Yamanaka-Ankersen for an eccentric target) (default: %(default)s)")  # fmt: skip
    p.add_argument("--steps-per-arc", type=int, default=None, metavar="STEPS",
                   help=f"RK4 steps per arc of the nonlinear truth, a positive multiple of --fov-samples "
                        f"(default: {DEFAULT_STEPS_PER_ARC})")  # fmt: skip
    p.add_argument("--fov-samples", type=int, default=None, metavar="SAMPLES",
                   help=f"position samples per arc for the largest line-of-sight angle, >= 1 "
                        f"(default: {DEFAULT_FOV_SAMPLES})")  # fmt: skip
    p.add_argument("--chunk-size", type=int, default=None, metavar="RUNS",
                   help=f"most runs per vmapped call; bounds memory, each size compiles once "
                        f"(default: {DEFAULT_CHUNK})")  # fmt: skip
    p.add_argument(
        "--plot-runs",
        type=int,
        default=50,
        metavar="RUNS",
        help="runs drawn in the trajectory plot, 0 for none (default: %(default)s)",
    )
    p.set_defaults(func=run)
    return p


def load_scenario(path, note=None):
    """Read a scenario file: returns (data dict, Scenario, (N,) firing times array).

    The Scenario has the sensor's real cone; the times are planned inside the cone tightened
    by ``constraints.fov_margin_deg``. ``note`` as for :func:`scenario_from_dict`. Raises
    InputError naming the field.
    """
    data = read_scenario_file(path)
    scn, times = scenario_from_dict(data, note=note)
    return data, scn, times


def read_scenario_file(path):
    """The JSON object of a scenario file; raises InputError naming the file's problem."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise InputError(f"scenario: cannot read {path}: {e.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(
            f"scenario: {path} is not valid UTF-8 (byte 0x{raw[e.start]:02x} at offset {e.start})"
        ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"scenario: {path} is not valid JSON: {e}") from None
    except RecursionError:
        raise InputError(f"scenario: {path} is JSON nested too deeply to read") from None
    except ValueError as e:
        raise InputError(f"scenario: {path} is unreadable JSON: {e}") from None
    if not isinstance(data, dict):
        raise InputError("scenario: the file must hold a JSON object")
    return data


def scenario_from_dict(data, note=None):
    """(Scenario, (N,) times) from a parsed scenario object; raises InputError naming the field.

    The Scenario is the sensor's (the real cone, against which a flown trajectory is judged);
    the nominal times are planned (firing "search" or "optimize") or evaluated inside the
    cone tightened by ``constraints.fov_margin_deg``. ``note``: optional callable(N, kind),
    called after the input checks and before the nominal is planned.
    """
    scn, times, _ = nominal_from_dict(data, note=note)
    return scn, times


def nominal_from_dict(data, note=None):
    """:func:`scenario_from_dict` and the planning margin: (sensor Scenario, (N,) times,
    ``constraints.fov_margin_deg`` [deg], 0 when not given)."""
    import jax.numpy as jnp

    from ._io import explicit_times, parse_scenario

    try:
        parsed = parse_scenario(data, extra_keys=("errors",))
        scn, N, (kind, _) = parsed.scenario, parsed.N, parsed.firing
        times = explicit_times(parsed)
        if times is not None:
            times = jnp.asarray(times, scn.r0.dtype)
            if note is not None:
                note(N, kind)
            return parsed.sensor, times, parsed.fov_margin_deg
    except ValueError as e:
        raise InputError(str(e)) from None
    from ._pipeline import plan

    if note is not None:
        note(N, kind, scn.target is not None)
    try:
        return parsed.sensor, plan(scn, N, method=kind, progress=False).best.times, parsed.fov_margin_deg
    except ValueError as e:  # GlideslopeError: no stage found a feasible plan
        raise InputError(f"firing: the nominal cannot be planned: {e}") from None


def errors_from(data, args):
    """GuidanceErrors: command-line options over the file's "errors" object over the defaults."""
    from ._guidance_errors import DEFAULT_ERRORS, GuidanceErrors
    from ._io import _number

    fe = data.get("errors", {}) or {}
    if not isinstance(fe, dict):
        raise InputError("errors: must be an object with keys " + ", ".join(ERROR_KEYS))
    for k in fe:
        if k not in ERROR_KEYS:
            raise InputError(f"errors.{k}: unknown key (expected one of {', '.join(ERROR_KEYS)})")
    defaults = {
        "nav_pos_sigma": DEFAULT_ERRORS.nav_pos_sigma,
        "nav_vel_sigma": DEFAULT_ERRORS.nav_vel_sigma,
        "burn_scale_sigma": DEFAULT_ERRORS.burn_scale_sigma,
        "burn_point_sigma_deg": DEFAULT_ERRORS.burn_point_sigma_deg,
    }
    vals = {}
    for k in ERROR_KEYS:
        opt = getattr(args, k, None)
        if opt is not None:
            v, where = opt, "--" + k.replace("_", "-")
        elif k in fe:
            try:
                v, where = _number(f"errors.{k}", fe[k]), f"errors.{k}"
            except ValueError as e:
                raise InputError(str(e)) from None
        else:
            v, where = defaults[k], k
        if not (math.isfinite(v) and v >= 0):
            raise InputError(f"{where}: a sigma must be finite and >= 0, got {v}")
        vals[k] = float(v)
    return GuidanceErrors.create(**vals)


def run(args) -> int:
    """Run the ``montecarlo`` subcommand from parsed args; returns the exit code."""
    import time

    from ._cli_common import _x64, compile_note
    from ._io import EXPLICIT_FIRINGS

    _x64()
    from ._montecarlo import DEFAULT_CHUNK, monte_carlo
    from ._plan import evaluate
    from ._plots import plot_monte_carlo
    from ._results import GlideslopeError
    from ._simulate import DEFAULT_FOV_SAMPLES, DEFAULT_STEPS_PER_ARC

    def note(N, kind, eccentric=False):
        if kind not in EXPLICIT_FIRINGS:
            compile_note(N, "eccentric target" if eccentric else "")
            print(f"planning the nominal (firing {kind}, N={N}) ...", file=sys.stderr, flush=True)
        else:
            print(f"evaluating the nominal (firing {kind}, N={N}) ...", file=sys.stderr, flush=True)

    try:
        if args.runs < 1:
            raise InputError(f"--runs: must be >= 1, got {args.runs}")
        steps = DEFAULT_STEPS_PER_ARC if args.steps_per_arc is None else args.steps_per_arc
        samples = DEFAULT_FOV_SAMPLES if args.fov_samples is None else args.fov_samples
        chunk = DEFAULT_CHUNK if args.chunk_size is None else args.chunk_size
        if samples < 1:
            raise InputError(f"--fov-samples: must be >= 1, got {samples}")
        if args.truth == "nonlinear" and (steps < 1 or steps % samples):
            raise InputError(f"--steps-per-arc: must be a positive multiple of --fov-samples = {samples}, got {steps}")
        if chunk < 1:
            raise InputError(f"--chunk-size: must be >= 1, got {chunk}")
        data = read_scenario_file(args.scenario)
        errors = errors_from(data, args)  # checked before the nominal is planned
        t0 = time.perf_counter()
        scn, times, margin = nominal_from_dict(data, note=note)
        try:
            plan = evaluate(scn, times)
        except (GlideslopeError, ValueError) as e:
            raise InputError(f"firing: the nominal plan cannot be evaluated: {e}") from None
        t_plan = time.perf_counter() - t0
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not bool(plan.feasible):
        print("warning: the nominal plan violates its constraints (flying it anyway)", file=sys.stderr)

    def progress(i, n):
        print(f"  chunk {i}/{n} done", file=sys.stderr, flush=True)

    print(f"Monte Carlo: {args.runs} runs, {args.truth} truth, seed {args.seed} ...", file=sys.stderr, flush=True)
    res = monte_carlo(
        scn, plan, errors, args.seed, args.runs, truth=args.truth, steps_per_arc=steps, fov_samples=samples,
        chunk_size=chunk, keep_trajectories=max(args.plot_runs, 0), progress=progress,
    )  # fmt: skip
    t_total = time.perf_counter() - t0
    print(format_summary(res, planning_s=t_plan, total_s=t_total, fov_margin_planned_deg=margin))
    os.makedirs(args.out, exist_ok=True)
    paths = plot_monte_carlo(res, args.out, max_trajectories=max(args.plot_runs, 0))
    summary = res.summary()
    summary["scenario_file"] = os.path.abspath(args.scenario)
    summary["seed"] = args.seed
    summary["steps_per_arc"] = steps
    summary["fov_samples"] = samples
    summary["plots"] = {k: os.path.basename(v) for k, v in paths.items()}
    summary["planning_time_s"] = t_plan
    summary["total_time_s"] = t_total
    summary["fov_margin_planned_deg"] = margin
    summary["nominal"]["fov_margin_deg"] = nominal_fov_margin(res)
    spath = os.path.join(args.out, "summary.json")
    from ._io import dumps

    with open(spath, "w") as f:
        f.write(dumps(summary, indent=2))
    print(f"wrote {spath} and {', '.join(os.path.basename(p) for p in paths.values())} to {args.out}")
    return 0


def main(argv=None) -> int:
    """Stand-alone entry point: ``python -m glideslope_jax._montecarlo_cli montecarlo ...``."""
    parser = argparse.ArgumentParser(prog="glideslope")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
