"""One set of XLA settings for every program the library compiles."""

from __future__ import annotations

import functools
import inspect

import jax
from jax._src import core as _core

from . import _executable_cache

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
    def __init__(self, fun, kwargs, options, cache_key=None):
        self._outer = jax.jit(fun, compiler_options=options, **kwargs)
        self._inner = jax.jit(fun, **kwargs)
        functools.update_wrapper(self, fun)
        # Static arguments by position and by name, each inferred from the other as jax.jit
        # does, so a static argument passed by keyword is still keyed by its value.
        nums, names = kwargs.get("static_argnums", ()), kwargs.get("static_argnames", ())
        nums, names = {nums} if isinstance(nums, int) else set(nums), {names} if isinstance(names, str) else set(names)
        try:
            params = list(inspect.signature(fun).parameters)
        except (TypeError, ValueError):
            params = []
        names |= {params[i] for i in nums if i < len(params)}
        nums |= {i for i, p in enumerate(params) if p in names}
        self._static = (nums, names)
        # What names this program across processes (the executable cache): the function,
        # the settings it was built with, and its XLA options; None keeps it out.
        self._program = None
        if cache_key is not None:
            name = f"{fun.__module__}.{getattr(fun, '__qualname__', type(fun).__name__)}"
            self._program = repr((name, cache_key, sorted(options.items()), sorted(kwargs.items(), key=str)))

    def __call__(self, *args, **kwargs):
        if not _core.trace_state_clean():
            return self._inner(*args, **kwargs)
        if self._program is not None and _executable_cache.executable_cache_dir() is not None:
            nums, names = self._static
            statics = (
                [(i, args[i]) for i in sorted(nums) if i < len(args)],
                sorted((k, kwargs[k]) for k in names if k in kwargs),
            )
            dyn_args = tuple(a for i, a in enumerate(args) if i not in nums)
            dyn_kwargs = {k: v for k, v in kwargs.items() if k not in names}
            key = _executable_cache.cache_key(self._program, statics, dyn_args, dyn_kwargs)
            if key is not None:
                return _executable_cache.load_or_compile(self._outer, key, args, kwargs, dyn_args, dyn_kwargs)
        return self._outer(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self._outer.lower(*args, **kwargs)

    def trace(self, *args, **kwargs):
        return self._outer.trace(*args, **kwargs)


def jit(fun=None, *, fast_compile=False, cache_key=None, **kwargs):
    """``jax.jit`` with :data:`COMPILER_OPTIONS` (:data:`FAST_COMPILE_OPTIONS` with
    ``fast_compile``); usable as ``functools.partial(jit, ...)``.

    ``cache_key``: a program that may be kept whole on disk when the executable cache is on
    (:func:`glideslope_jax.enable_executable_cache`): the settings a closure was built with
    (any value with a stable repr), or ``()`` for a module-level function, whose static
    arguments are read from each call."""
    if fun is None:
        return functools.partial(jit, fast_compile=fast_compile, cache_key=cache_key, **kwargs)
    return _Jitted(fun, kwargs, FAST_COMPILE_OPTIONS if fast_compile else COMPILER_OPTIONS, cache_key)
