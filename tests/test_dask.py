"""plan_batch on a Dask cluster (``client=``) and ``glideslope batch --scheduler``.

A LocalCluster of 2 worker processes plans 200 sampled rows (N from 4 to 10, one bucket)
bit for bit as this process does, in order; with one worker SIGKILLed while it plans, every
row still comes back exactly once, the same bits. The grid-and-refinement method keeps the
programs small: what is tested here is the distribution, the solver is tested elsewhere.
The workers inherit this run's persistent compilation cache (tests/conftest.py), so they
load the planner this process compiled."""

import json
import os
import signal

import jax
import numpy as np
import pytest

import glideslope_jax as gs
from glideslope_jax._batch_cli import sample_scenarios
from glideslope_jax._cli import main
from glideslope_jax._io import scenario_from_dict

distributed = pytest.importorskip("distributed")
import dask  # noqa: E402  (installed with distributed)

jax.config.update("jax_enable_x64", True)

CHUNK = 8


@pytest.fixture(scope="module")
def rows():
    return sample_scenarios(200, seed=7)


@pytest.fixture(scope="module")
def reference(rows):
    scns = gs.stack_scenarios([scenario_from_dict(r, validate=False)[0] for r in rows])
    Ns = np.array([r["impulses"] for r in rows])
    return scns, Ns, gs.plan_batch(scns, Ns, method="search", chunk=CHUNK, progress=False)


@pytest.fixture(scope="module")
def client(reference):  # after the reference: the workers find its program in the cache
    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        distributed.Client(cluster) as c,
    ):
        yield c


def _same(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True) for x, y in zip(la, lb)
    )


def test_dask_batch_equals_one_process_bit_for_bit(reference, client):
    scns, Ns, ref = reference
    got = gs.plan_batch(scns, Ns, method="search", chunk=CHUNK, progress=False, client=client)
    assert got.status.shape == (200,)
    assert _same(got, ref)
    assert np.sum(ref.status == 0) > 100


class _KillOnFirstChunk:
    """A progress bar that SIGKILLs a busy worker's process when the first chunk is done."""

    def __init__(self, client):
        self.client, self.killed, self.n = client, None, 0

    def update(self, n):
        self.n += n
        if self.killed is None:
            busy = [w for w, tasks in self.client.processing().items() if tasks]
            pids = self.client.run(os.getpid, workers=busy[:1])
            ((addr, pid),) = pids.items()
            os.kill(pid, signal.SIGKILL)
            self.killed = (addr, pid)

    def set_description(self, desc):
        pass

    def close(self):
        pass


def test_dask_batch_survives_a_killed_worker(reference, client):
    scns, Ns, ref = reference
    bar = _KillOnFirstChunk(client)
    got = gs.plan_batch(scns, Ns, method="search", chunk=CHUNK, progress=bar, client=client)
    assert bar.killed is not None
    assert bar.n == 200  # every chunk counted once
    assert _same(got, ref)  # every row once, in order, the same bits
    client.wait_for_workers(2, timeout=120)
    assert bar.killed[1] not in client.run(os.getpid).values()


def test_cli_batch_scheduler(rows, client, tmp_path):
    src = tmp_path / "rows.jsonl"
    src.write_text("".join(json.dumps(r) + "\n" for r in rows[:40]))
    addr = client.scheduler.address
    local, remote = tmp_path / "local.jsonl", tmp_path / "remote.jsonl"
    common = ["--method", "search", "--chunk", str(CHUNK)]
    assert main(["batch", str(src), "--out", str(local), *common]) == 0
    assert main(["batch", str(src), "--out", str(remote), *common, "--scheduler", addr]) == 0
    assert remote.read_bytes() == local.read_bytes()


def test_cli_batch_scheduler_unreachable_is_a_usage_error(rows, tmp_path, capsys):
    src = tmp_path / "rows.jsonl"
    src.write_text(json.dumps(rows[0]) + "\n")
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        code = main(["batch", str(src), "--out", str(tmp_path / "o.jsonl"), "--scheduler", "tcp://127.0.0.1:9"])
    assert code == 2
    assert "--scheduler: cannot reach" in capsys.readouterr().err
