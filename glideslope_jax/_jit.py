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


class _Jitted:
    # jax.jit accepts compiler options only on an outermost program: called inside another
    # trace, the plain jit runs (the outer program's options then apply).
    def __init__(self, fun, kwargs):
        self._outer = jax.jit(fun, compiler_options=COMPILER_OPTIONS, **kwargs)
        self._inner = jax.jit(fun, **kwargs)
        functools.update_wrapper(self, fun)

    def __call__(self, *args, **kwargs):
        return (self._outer if _core.trace_state_clean() else self._inner)(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self._outer.lower(*args, **kwargs)

    def trace(self, *args, **kwargs):
        return self._outer.trace(*args, **kwargs)


def jit(fun=None, **kwargs):
    """``jax.jit`` with :data:`COMPILER_OPTIONS`; usable as ``functools.partial(jit, ...)``."""
    if fun is None:
        return functools.partial(jit, **kwargs)
    return _Jitted(fun, kwargs)
