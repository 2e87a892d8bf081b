"""Input checks shared by the scenario and its target orbit: numbers that name their field.

Below every model module, so that a lower module (the target orbit, :mod:`._ya`) and the
scenario (:mod:`._scenario`) check their numbers with one helper.
"""

from __future__ import annotations

import math
import numbers

import numpy as np


def brief(v, width=80):
    """repr of a value, cut to one short line for an error message."""
    r = repr(v).replace("\n", " ")
    return r if len(r) <= width else r[: width - 3] + "..."


def _is_number(x):
    """A real number that is not a bool or a string: Python and NumPy ints and floats, 0-d arrays."""
    if isinstance(x, (bool, np.bool_, str, bytes)):
        return False
    if isinstance(x, numbers.Real):
        return True
    dt = getattr(x, "dtype", None)
    return dt is not None and np.shape(x) == () and np.dtype(dt).kind in "iuf"


def _scalar(name, v, validate, positive):
    x = math.nan
    if _is_number(v):
        try:
            x = float(v)
        except (TypeError, ValueError, OverflowError):
            x = math.nan if not validate else math.inf
    elif validate:
        raise ValueError(f"{name}: must be a number, got {brief(v)}")
    if validate and not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {brief(v)}")
    if validate and positive and not x > 0:
        raise ValueError(f"{name}: must be > 0, got {x}")
    return x
