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
import subprocess
import sys
import textwrap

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
FLAGS = f"--xla_force_host_platform_device_count={len(jax.local_devices())}"
"""The device layout of the workers and of the reference process: this process's (a chunk
laid out over other devices agrees to an ulp, not bit for bit)."""

REFERENCE = textwrap.dedent(
    """
    import sys
    import jax
    import numpy as np
    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, sys.argv[2])
    import test_dask as t
    scns, Ns = t.batch()
    b = t.gs.plan_batch(scns, Ns, method="search", chunk=t.CHUNK, progress=False)
    np.savez(sys.argv[1], *[np.asarray(x) for x in jax.tree_util.tree_leaves(b)])
    """
)


def batch():
    rows = sample_scenarios(200, seed=7)
    scns = gs.stack_scenarios([scenario_from_dict(r, validate=False)[0] for r in rows])
    return scns, np.array([r["impulses"] for r in rows])


def _env():
    env = {k: v for k, v in os.environ.items() if k != "GLIDESLOPE_HOST_DEVICES"}
    return {**env, "XLA_FLAGS": FLAGS}


@pytest.fixture(scope="module")
def rows():
    return sample_scenarios(200, seed=7)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The batch as a fresh process plans it: a process's numbers can move by an ulp with
    what it traced before (after a default-method batch in the same process the same chunk
    program's rows differ by ulps), and this test's process has run other tests."""
    out = tmp_path_factory.mktemp("ref") / "ref.npz"
    here = os.path.dirname(os.path.abspath(__file__))
    r = subprocess.run([sys.executable, "-c", REFERENCE, str(out), here], env=_env(), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    with np.load(out) as z:
        leaves = [z[f"arr_{i}"] for i in range(len(z.files))]
    scns, Ns = batch()
    return scns, Ns, leaves


@pytest.fixture(scope="module")
def client(reference):  # after the reference: the workers find its program in the cache
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, env={"XLA_FLAGS": FLAGS}
        ) as cluster,
        distributed.Client(cluster) as c,
    ):
        assert set(c.run(lambda: len(jax.local_devices())).values()) == {len(jax.local_devices())}
        yield c


@pytest.fixture(autouse=True)
def _one_host_device(monkeypatch):
    # main() would otherwise set XLA_FLAGS for later subprocesses of this test session.
    monkeypatch.setenv("GLIDESLOPE_HOST_DEVICES", "1")


def _same(a, lb):
    la = jax.tree_util.tree_leaves(a)
    bad = [
        i for i, (x, y) in enumerate(zip(la, lb)) if not np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
    ]
    for i in bad[:5]:
        x, y = np.asarray(la[i], float), np.asarray(lb[i], float)
        diff = (x != y) & ~(np.isnan(x) & np.isnan(y))
        rows = np.flatnonzero(diff.reshape(len(x), -1).any(axis=1))
        print(f"leaf {i}: rows {rows[:10].tolist()} differ, max |diff| {np.nanmax(np.abs(x - y)):.3g}")
    return len(la) == len(lb) and not bad


def test_dask_batch_equals_one_process_bit_for_bit(reference, client):
    scns, Ns, ref = reference
    got = gs.plan_batch(scns, Ns, method="search", chunk=CHUNK, progress=False, client=client)
    assert got.status.shape == (200,)
    assert _same(got, ref)
    assert np.sum(ref[0] == 0) > 100  # the status leaf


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
    cmd = [sys.executable, "-m", "glideslope_jax._cli", "batch", str(src), *common, "--out", str(local)]
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True)  # a fresh process, as above
    assert r.returncode == 0, r.stderr[-3000:]
    assert main(["batch", str(src), "--out", str(remote), *common, "--scheduler", addr]) == 0
    assert remote.read_bytes() == local.read_bytes()


def test_cli_batch_scheduler_unreachable_is_a_usage_error(rows, tmp_path, capsys):
    src = tmp_path / "rows.jsonl"
    src.write_text(json.dumps(rows[0]) + "\n")
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        code = main(["batch", str(src), "--out", str(tmp_path / "o.jsonl"), "--scheduler", "tcp://127.0.0.1:9"])
    assert code == 2
    assert "--scheduler: cannot reach" in capsys.readouterr().err
