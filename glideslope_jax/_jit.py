"""One set of XLA settings for every program the library compiles."""

from __future__ import annotations

import functools

import jax
from jax._src import core as _core

COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False, "xla_cpu_experimental_ynn_fusion_type": ""}
"""XLA options of every jitted program of the library, set per program (nothing global is
changed). Other backends ignore CPU options.

* ``xla_cpu_use_fusion_emitters: False``: with XLA's newer CPU fusion emitters (its default)
  the planner's XLA compile takes about 1.5x as long and the vectorised field-of-view search
  runs about half as fast as with the classic emitters, which give the same numbers
  (``benchmarks/bench_compile.py``, the ``plan, XLA defaults`` row; ``benchmarks/bench_grid.py``).
* ``xla_cpu_experimental_ynn_fusion_type: ""`` (no YNNPACK fusions): by default XLA hands
  reductions and small dots to YNNPACK kernels once an array is large enough, and those
  round differently from XLA's own loops, so a batch row came out some ulps apart in a
  chunk of 32 rows and of 4 (the Newton stage then amplified them into a different
  iterate). Without them every row's arithmetic is bit-identical whatever its chunk or
  device (``tests/test_batch.py``), at no measured cost in speed.
"""

FAST_COMPILE_OPTIONS = {**COMPILER_OPTIONS, "xla_backend_optimization_level": 0}
"""XLA options of the programs that plan or evaluate one scenario per call (:func:`plan`,
:func:`evaluate`, :func:`newton_times`, the beta root, the Adam stages, one simulated run):
:data:`COMPILER_OPTIONS` without LLVM's optimisation passes. Such a program's first call is
almost all compilation: these about halve the CPU time of its XLA compile for a run up to
about twice as long (``benchmarks/bench_compile.py`` times both, its ``COMPILER_OPTIONS``
rows beside ``plan`` and ``evaluate``; commit e39dbb3's message has more pairs). The
numbers agree to rounding, a few ulps, not bit for bit (the optimised machine code rounds
some steps otherwise). The throughput programs (``grid_search``, batches, Monte Carlo
chunks) keep :data:`COMPILER_OPTIONS`.
"""


class _Jitted:
    # jax.jit accepts compiler options only on an outermost program: called inside another
    # trace, the plain jit runs (the outer program's options then apply).
    def __init__(self, fun, kwargs, options):
        self._outer = jax.jit(fun, compiler_options=options, **kwargs)
        self._inner = jax.jit(fun, **kwargs)
        functools.update_wrapper(self, fun)

    def __call__(self, *args, **kwargs):
        return (self._outer if _core.trace_state_clean() else self._inner)(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self._outer.lower(*args, **kwargs)

    def trace(self, *args, **kwargs):
        return self._outer.trace(*args, **kwargs)


def jit(fun=None, *, fast_compile=False, **kwargs):
    """``jax.jit`` with :data:`COMPILER_OPTIONS` (:data:`FAST_COMPILE_OPTIONS` with
    ``fast_compile``); usable as ``functools.partial(jit, ...)``."""
    if fun is None:
        return functools.partial(jit, fast_compile=fast_compile, **kwargs)
    return _Jitted(fun, kwargs, FAST_COMPILE_OPTIONS if fast_compile else COMPILER_OPTIONS)
