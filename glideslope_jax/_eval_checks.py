"""Host-side checks of :func:`glideslope_jax.evaluate`'s concrete arguments, before anything
is compiled: a ValueError that names the field."""

from __future__ import annotations

import numpy as np

from ._scenario import MAX_DURATION, brief
from ._timing import MAX_IMPULSES, check_times


def _is_real(x):
    if isinstance(x, (bool, np.bool_, str, bytes)):
        return False
    dt = getattr(x, "dtype", None)
    if dt is not None:
        return np.dtype(dt).kind in "iuf"
    return isinstance(x, (int, float))


def _times_array(times):
    """Concrete firing times as a float array; a ValueError naming ``times`` for anything that
    is not a 1-D sequence of 2 to MAX_IMPULSES numbers."""
    if isinstance(times, (str, bytes, dict)) or (not hasattr(times, "__len__") and not hasattr(times, "shape")):
        raise ValueError(f"times: must be a 1-D list or array of numbers [s], got {brief(times)}")
    n = len(times) if not hasattr(times, "shape") else (np.shape(times)[0] if np.ndim(times) else 0)
    if n > MAX_IMPULSES:
        raise ValueError(f"times: at most {MAX_IMPULSES} firing times, got {n}")
    if hasattr(times, "dtype"):
        if np.dtype(times.dtype).kind not in "iuf":
            raise ValueError(f"times: must be numbers [s], got an array of {np.dtype(times.dtype)}")
        return times
    if not all(_is_real(x) for x in times):
        raise ValueError(f"times: must be a 1-D list of numbers [s], got {brief(times)}")
    return [float(x) for x in times]


def _check_times(times):
    t = check_times(times)
    if t[-1] > MAX_DURATION:
        raise ValueError(f"times: the last firing time must be at most {MAX_DURATION:g} s, got {t[-1]}")
