"""Two processes under ``jax.distributed`` plan one batch together (issue #16, item 1).

Two processes on localhost (CPU, gloo collectives) each call ``plan_batch`` and
``evaluate_batch`` with the same 200 sampled rows (N from 4 to 10); each plans its share of
the chunks on its own device and gets every row back. Both results equal the
single-process batch bit for bit, in order. Then the same job runs ``glideslope batch
--distributed`` on those rows: process 0's output file is byte for byte a single process's.
"""

import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np

import glideslope_jax as gs
from glideslope_jax._batch_cli import sample_scenarios
from glideslope_jax._io import parse_scenario

ROWS = 200
CODE = textwrap.dedent(
    """
    import sys
    import numpy as np
    import jax
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=sys.argv[1], num_processes=2, process_id=int(sys.argv[2]))
    sys.path.insert(0, sys.argv[4])
    import test_multiprocess as t
    scns, Ns, times = t.batch()
    assert jax.process_count() == 2 and len(jax.local_devices()) == 1
    b = t.plan(scns, Ns)
    p = t.evaluate(scns, times)
    np.savez(sys.argv[3], **t.flat(b, p))
    # The CLI in the same job: each process plans its share of the chunks, process 0 writes.
    from glideslope_jax._cli import main
    assert main(["batch", sys.argv[5], "--out", sys.argv[6], *t.CLI, "--distributed"]) == 0
    """
)
CLI = ["--method", "search", "--chunk", "32"]


def batch():
    ps = [parse_scenario(r) for r in sample_scenarios(ROWS, seed=11)]
    scns = gs.stack_scenarios([p.scenario for p in ps])
    times = np.stack([np.asarray(gs.equal_times(p.scenario.duration, 6)) for p in ps])
    return scns, np.array([p.N for p in ps]), times


def plan(scns, Ns):
    return gs.plan_batch(scns, Ns, method="search", chunk=32, progress=False)


def evaluate(scns, times):
    return gs.evaluate_batch(scns, times, chunk=64, progress=False)


def flat(b, p):
    out = {f"plan.{k}": np.asarray(v) for k, v in zip(gs.Plan._fields, b.best)}
    out.update({f"batch.{k}": np.asarray(v) for k, v in zip(gs.BatchResult._fields, b) if k != "best"})
    out.update({f"eval.{k}": np.asarray(v) for k, v in zip(gs.Plan._fields, p)})
    return out


def _port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_equal_one_process(tmp_path):
    addr = f"127.0.0.1:{_port()}"
    here = os.path.dirname(os.path.abspath(__file__))
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    src = tmp_path / "rows.jsonl"
    src.write_text("".join(json.dumps(r) + "\n" for r in sample_scenarios(ROWS, seed=11)))
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                CODE,
                addr,
                str(i),
                str(tmp_path / f"p{i}.npz"),
                here,
                str(src),
                str(tmp_path / f"cli{i}.jsonl"),
            ],  # fmt: skip
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for i in range(2)
    ]
    errs = []
    for p in procs:
        try:
            _, err = p.communicate(timeout=600)
        finally:
            p.kill()
        errs.append(err)
    assert [p.returncode for p in procs] == [0, 0], "\n".join(e[-3000:] for e in errs)
    scns, Ns, times = batch()
    want = flat(plan(scns, Ns), evaluate(scns, times))
    assert sorted(set(Ns.tolist())) == list(range(4, 11))
    for i in range(2):
        got = np.load(tmp_path / f"p{i}.npz")
        assert sorted(got.files) == sorted(want)
        for k, v in want.items():
            np.testing.assert_array_equal(got[k], v, err_msg=f"process {i}: {k}")
    assert np.any(want["batch.status"] == 0)  # some rows planned ok
    # glideslope batch --distributed: process 0 wrote what one process writes, process 1 nothing
    from glideslope_jax._cli import main

    assert main(["batch", str(src), "--out", str(tmp_path / "one.jsonl"), *CLI]) == 0
    assert (tmp_path / "cli0.jsonl").read_bytes() == (tmp_path / "one.jsonl").read_bytes()
    assert not (tmp_path / "cli1.jsonl").exists()
