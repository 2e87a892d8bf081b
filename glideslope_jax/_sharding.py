"""Device layout shared by every vmapped program: a 1-D mesh over the devices and the row
grouping that keeps a row's arithmetic independent of how many rows share a chunk."""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ._jit import jit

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


def local_mesh(devices=None) -> Mesh:
    """:func:`device_mesh` over this process's own devices among ``devices``: in a
    multi-controller job (``jax.distributed``) each process runs its share of a batch's
    chunks on them (see :func:`glideslope_jax.plan_batch`); in one process, every device."""
    devices = jax.devices() if devices is None else list(devices)
    mine = [d for d in devices if d.process_index == jax.process_index()]
    if not mine:
        raise ValueError(f"devices: none of them belongs to this process ({jax.process_index()})")
    return Mesh(np.array(mine), ("batch",))


def rows_program(fn, mesh: Mesh, split, cache_key=None):
    """``fn`` over rows, compiled once, its rows split over ``mesh``: (jitted program, the
    rows' NamedSharding). ``split``: per argument, whether it is split over the rows (True)
    or given whole to every device (False); outputs are split. ``cache_key``: the settings
    ``fn`` was built with, for the executable cache (:func:`glideslope_jax._jit.jit`).

    Each device runs ``fn`` on its own rows (shard_map): under a plain sharded jit a vmapped
    solver's while loops are global, each iteration an all-reduce of the rows' "go on" flags
    and a wait for the other devices' rows. The rows come out bit for bit the same either way.
    """
    spec = PartitionSpec("batch")
    shard = NamedSharding(mesh, spec)
    specs = tuple(spec if s else PartitionSpec() for s in split)
    local = jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=spec, check_vma=False)
    program = jit(
        local, in_shardings=tuple(shard if s else None for s in split), out_shardings=shard, cache_key=cache_key
    )
    return program, shard
