"""Shared fixtures. float64 is switched on here, at import, before any test builds an array."""

import contextlib
import os

# One persistent compilation cache for the whole run: the pytest workers, the notebook kernels
# and the subprocesses (which inherit the environment) compile the same planners, and XLA's
# cache key is the program itself, so a changed program never hits a stale entry. It lives in
# the checkout (<repo>/.cache/xla, git-ignored; rm -rf .cache/xla clears it), so it goes away
# with the checkout; JAX_COMPILATION_CACHE_DIR in the environment still chooses another folder.
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(REPO_ROOT, ".cache", "xla"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
# Compiled planners whole beside it (glideslope_jax._executable_cache), where the command-line
# tool keeps them for that XLA folder: a program one process has compiled, the others load
# without tracing it again.
os.environ.setdefault(
    "GLIDESLOPE_EXECUTABLE_CACHE", os.environ["JAX_COMPILATION_CACHE_DIR"].rstrip("/") + "-executables"
)

# Silent promotions fail loudly: no implicit dtype mixing (a float32 array meeting a float64
# one), and no implicit rank broadcasting ((M, 1) against (S,) must be written out). Set in the
# environment, so the subprocesses (notebook kernels, CLI runs, multi-process and Dask
# workers) trace under the same settings: the executable cache's key holds them, and with
# them the same the subprocesses load the planners the workers compiled (and the reverse).
os.environ.setdefault("JAX_NUMPY_DTYPE_PROMOTION", "strict")
os.environ.setdefault("JAX_NUMPY_RANK_PROMOTION", "raise")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", os.environ["JAX_NUMPY_DTYPE_PROMOTION"])
jax.config.update("jax_numpy_rank_promotion", os.environ["JAX_NUMPY_RANK_PROMOTION"])

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import glideslope_jax as g  # noqa: E402

# Paper approach line (MODEL.md section 7): 10 km -> 150 m on V-bar, 10 m/s -> 0.1 m/s.
RD0, RDT, RHO_T = 10.0, 0.1, 9850.0


def fast_jit(fun, **kwargs):
    """``jax.jit`` with the library's FAST_COMPILE_OPTIONS (no LLVM optimiser): the tests' own
    programs that run a few times (finite differences, references) compile in about half the
    time of plain ``jax.jit``, whose XLA defaults the library's tests keep where a user's own
    jit is what they check (jit against eager). Not for programs compared bit for bit with
    the library's throughput programs (COMPILER_OPTIONS), which round some steps otherwise."""
    return jax.jit(fun, compiler_options=g.FAST_COMPILE_OPTIONS, **kwargs)


@contextlib.contextmanager
def compile_events():
    """The JAX compile events (tracing, lowering, XLA compile) of the calls inside the block,
    as a list that fills while it runs: empty when they ran programs compiled before."""
    events = []

    def listen(event, seconds, **kw):
        if event.startswith("/jax/core/compile/"):
            events.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield events
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


def cw_matrix(n):
    """CW system matrix A of MODEL.md section 1, written out independently of the library.

    State [x y z vx vy vz]: x'' = 2 n z', y'' = -n^2 y, z'' = -2 n x' + 3 n^2 z.
    """
    a = np.zeros((6, 6))
    a[0, 3] = a[1, 4] = a[2, 5] = 1.0
    a[3, 5] = 2.0 * n
    a[4, 1] = -(n**2)
    a[5, 3] = -2.0 * n
    a[5, 2] = 3.0 * n**2
    return a


def column_times(scn, column):
    """Firing times of a Table 1 column: equal spacing of the scenario's T, else as printed."""
    if column == "equal":
        return np.asarray(g.equal_times(scn.duration, 6))
    return np.asarray(g.TABLE1[column]["times"], dtype=float)


@pytest.fixture(scope="module")
def scn():
    """The paper's approach scenario with the constraints of cases 2 and 3, T = 4581.91 s."""
    return g.paper_approach()


@pytest.fixture(scope="module")
def n_orbit():
    """Mean motion at 400 km [rad/s]."""
    return float(g.mean_motion(400e3))


@pytest.fixture(scope="module")
def table_plans(scn):
    """Plans of the three Table 1 columns, evaluated once per module."""
    return {c: g.evaluate(scn, column_times(scn, c)) for c in ("equal", "logmap", "optimized")}
