"""A one-device program loaded once for several devices, as one program of a replica per
device: every device runs the same machine code (the batch planner's programs on a machine
of several devices, :func:`glideslope_jax._jit.chained`)."""

from __future__ import annotations

import jax
import numpy as np


def replicated(serialized, devices):
    """A one-device program (its :func:`glideslope_jax._executable_cache.serialized` form)
    loaded once to run on every one of ``devices``, as one program of as many replicas: its
    machine code unchanged, so each device's rows get the numbers the one-device program gives
    them, bit for bit, without a compile (a program split over the devices by XLA's
    partitioner was compiled otherwise, and rounded some steps differently). Called with arrays split over a ``"batch"`` mesh of
    ``devices`` (each device's shard as the one-device program takes it); returns its outputs
    so split."""
    return _Replicated(serialized, list(devices))


class _Replicated:
    # See replicated(). The executable is loaded with a replica per device; its inputs are
    # the arguments' leaves it keeps (jit drops the unused ones), each a global array whose
    # per-device buffers are that device's arguments.
    def __init__(self, serialized, devices):
        import io

        from jax._src.lib import xla_client as xc
        from jax.experimental import serialize_executable as se
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        payload, self.in_tree, self.out_tree = serialized
        backend = devices[0].client

        class _Unpickler(se._JaxPjrtUnpickler):
            def __init__(self, file):
                super().__init__(file, backend, devices)

            def persistent_load(self, pid):
                if pid[0] != "exec":
                    return super().persistent_load(pid)
                options = xc.CompileOptions()
                options.num_replicas = len(devices)
                options.device_assignment = xc.DeviceAssignment.create(np.array([[d.id] for d in devices]))
                return backend.deserialize_executable(pid[1], self.execution_devices, options)

        unloaded = _Unpickler(io.BytesIO(payload)).load()[0]
        self.executable = unloaded.xla_executable
        self.kept = sorted(unloaded.kept_var_idx)
        self.split = NamedSharding(Mesh(np.array(devices), ("batch",)), PartitionSpec("batch"))

    def __call__(self, *args):
        leaves, tree = jax.tree_util.tree_flatten((args, {}))
        if tree != self.in_tree:
            raise TypeError(f"arguments {tree} for a program of {self.in_tree}")
        per = self.executable.execute_sharded([leaves[i] for i in self.kept]).disassemble_into_single_device_arrays()
        outs = [
            jax.make_array_from_single_device_arrays((len(p) * p[0].shape[0], *p[0].shape[1:]), self.split, p)
            for p in per
        ]
        return jax.tree_util.tree_unflatten(self.out_tree, outs)


def trim_memory():
    """Give the memory freed by dropped programs back to the system (glibc keeps it otherwise:
    hundreds of MB for a batch planner's programs); nothing where there is no glibc."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
