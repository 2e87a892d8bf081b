"""Device layout shared by every vmapped program: a 1-D mesh over the devices and the row
grouping that keeps a row's arithmetic independent of how many rows share a chunk."""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh

ROW_GROUP = 4
"""Rows per device come in multiples of this (four float64 lanes of a 256-bit vector):
then a row's arithmetic, gradients included, is bit-identical whatever the chunk size."""


def device_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: every JAX device)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.array(devices), ("batch",))


def padded_size(count, ndev):
    """The smallest multiple of ROW_GROUP x ndev that holds ``count`` rows."""
    group = ROW_GROUP * ndev
    return max(group, -(-count // group) * group)
