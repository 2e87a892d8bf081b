"""The executable cache: a compiled program written whole, loaded back, and the same numbers.

Each test points the cache at its own temporary folder and then back where it was (the suite
runs with the cache in <repo>/.cache/xla-executables, tests/conftest.py). The program is
evaluate()'s single-program form (``programs.evaluate_jit``, what evaluate() runs inside a
trace; on concrete values it runs two programs compiled together, whose files the chain's own
test checks), small; JAX's in-memory caches are cleared first, so what a test writes is a
fresh compile, as a new process would write it.
"""

import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import glideslope_jax as gs
from glideslope_jax import _executable_cache as ec
from glideslope_jax.programs import evaluate_jit

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def cache(tmp_path):
    before = gs.executable_cache_dir()
    jax.clear_caches()
    folder = tmp_path / "exe"
    gs.enable_executable_cache(folder)
    yield folder
    gs.enable_executable_cache(before)


def _leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True) for x, y in zip(la, lb)
    )


def _evaluate(scn, times, fov_samples=gs.FOV_SAMPLES):
    return evaluate_jit(scn, jax.numpy.asarray(times), None, True, fov_samples)


@pytest.fixture(scope="module")
def case():
    scn = gs.paper_approach()
    times = np.asarray(gs.TABLE1["logmap"]["times"], float)
    # The reference: the plain jitted program, the cache off.
    before = gs.executable_cache_dir()
    gs.enable_executable_cache(None)
    ref = _evaluate(scn, times)
    gs.enable_executable_cache(before)
    return scn, times, ref


def test_written_then_loaded_with_the_same_numbers(cache, case, monkeypatch):
    scn, times, ref = case
    first = _evaluate(scn, times)
    files = sorted(cache.glob("*.exe"))
    assert len(files) == 1 and files[0].stat().st_size > 0
    assert _leaves_equal(first, ref)
    # A new process's view: nothing in memory, so the program must come from the file; a
    # compile now would be a miss.
    ec._LOADED.clear()

    def no_compile(*a, **k):
        raise AssertionError("compiled again instead of loading the file")

    monkeypatch.setattr(ec, "_fresh_compile", no_compile)
    again = _evaluate(scn, times)
    assert _leaves_equal(again, ref)
    assert sorted(cache.glob("*.exe")) == files


def test_keys_follow_static_settings_and_argument_types(cache, case):
    scn, times, _ = case
    _evaluate(scn, times)
    _evaluate(scn, times, fov_samples=16)  # a static setting: another program
    _evaluate(scn, list(times))  # the same shapes and dtypes: the same program
    assert len(list(cache.glob("*.exe"))) == 2
    _evaluate(scn, [*times[:4], times[-1]])  # N = 5: another shape, another program
    assert len(list(cache.glob("*.exe"))) == 3
    key = ec.cache_key("p", (), (np.ones(3),), {})
    assert key == ec.cache_key("p", (), (np.zeros(3),), {})  # values do not matter
    assert key != ec.cache_key("p", (), (np.ones(4),), {})
    assert key != ec.cache_key("p", (), (np.ones(3, np.float32),), {})
    assert key != ec.cache_key("p", (6,), (np.ones(3),), {})
    assert ec.cache_key("p", (object(),), (np.ones(3),), {}) is None  # no stable text: not cached


def test_a_broken_file_is_compiled_again_and_replaced(cache, case):
    scn, times, ref = case
    _evaluate(scn, times)
    (path,) = cache.glob("*.exe")
    path.write_bytes(b"not an executable")
    ec._LOADED.clear()
    assert _leaves_equal(_evaluate(scn, times), ref)
    assert path.stat().st_size > 1000


def test_off_by_default_and_beside_the_cli_xla_cache(tmp_path):
    # A library user gets no files unless they ask: the default is off, and the command-line
    # tool's folder sits beside its XLA cache.
    env = {k: v for k, v in os.environ.items() if k != "GLIDESLOPE_EXECUTABLE_CACHE"}
    env["JAX_COMPILATION_CACHE_DIR"] = str(tmp_path / "xla")
    code = (
        "import glideslope_jax as gs, glideslope_jax._cli_common as c\n"
        "print(gs.executable_cache_dir())\n"
        "c._x64(); print(gs.executable_cache_dir())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["None", str(tmp_path / "xla") + "-executables"]
    env["GLIDESLOPE_EXECUTABLE_CACHE"] = "off"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["None", "None"]


def test_a_chain_is_written_then_loaded_whole(cache, monkeypatch):
    # compile_chain: each program's output shapes feed the next one's trace; with the cache
    # on, every program is written, and a new process's chain loads them all (no compile).
    from glideslope_jax import _jit

    f = _jit.jit(lambda x: (2.0 * x, x.sum()), cache_key=("test_chain_f",))
    g = _jit.jit(lambda y, s: y + s, cache_key=("test_chain_g",))
    x = jax.numpy.arange(4.0)
    steps = [(f, lambda infos: (x,)), (g, lambda infos: infos[0])]
    cf, cg = _jit.compile_chain(steps)
    assert np.array_equal(np.asarray(cg(*cf(x))), 2.0 * np.arange(4.0) + 6.0)
    assert len(list(cache.glob("*.exe"))) == 2
    ec._LOADED.clear()

    def no_compile(*a, **k):
        raise AssertionError("compiled again instead of loading the file")

    monkeypatch.setattr(_jit, "_compile", no_compile)
    cf2, cg2 = _jit.compile_chain(steps)
    assert np.array_equal(np.asarray(cg2(*cf2(x))), np.asarray(cg(*cf(x))))

    # load=False (the planner's retry when a loaded file cannot run) compiles every program.
    monkeypatch.undo()
    compiled = []
    real = _jit._compile
    monkeypatch.setattr(
        _jit,
        "_compile",
        lambda lowered, key, lock=None, movable=False: compiled.append(key) or real(lowered, key, lock, movable),
    )
    cf3, cg3 = _jit.compile_chain(steps, load=False)
    assert len(compiled) == 2 and np.array_equal(np.asarray(cg3(*cf3(x))), np.asarray(cg(*cf(x))))


_CLAIM_CHILD = """
import sys, time, jax
jax.config.update("jax_enable_x64", True)
import glideslope_jax as gs
from glideslope_jax import _jit
gs.enable_executable_cache(sys.argv[1])


def slow(x):
    with open(sys.argv[2], "a") as f:
        f.write("traced\\n")
    time.sleep(3.0)  # a long trace: the other process asks for the program meanwhile
    return 2.0 * x


print(float(_jit.jit(slow, cache_key=("test_claim_slow",))(jax.numpy.arange(3.0)).sum()))
"""


def test_two_processes_compile_a_program_once(tmp_path):
    # Two processes that want the same program at once (two pytest workers, two Dask
    # workers): the second waits for the first one's compile and loads its file instead of
    # tracing and compiling the program again.
    traced = tmp_path / "traced.txt"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _CLAIM_CHILD, str(tmp_path / "exe"), str(traced)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    assert [o[0].split() for o in outs] == [["6.0"], ["6.0"]]
    assert traced.read_text().splitlines() == ["traced"]
    assert len(list((tmp_path / "exe").glob("*.exe"))) == 1


def test_names_do_not_follow_xla_flags_set_after_the_backend_started(cache, monkeypatch):
    # The backend reads XLA_FLAGS once; a later change (the CLI's split_host_devices run in
    # this process) must not rename the programs this process and the others share.
    before = ec._file("a program")
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert ec._file("a program") == before


def test_a_one_device_program_has_one_name_whatever_the_host_device_count(tmp_path):
    """The batch planner compiled in a one-device process is found by a process with four
    host devices (its device 0 runs it, and its other devices get it moved), and the
    arguments' devices are in the name: the same program on device 1 is another file."""
    code = (
        "import sys, jax, numpy as np; from glideslope_jax import _executable_cache as ec\n"
        "x = [jax.device_put(np.ones(3), d) for d in jax.devices()[:2]]\n"
        "print(*(ec._file(ec.cache_key('p', ([], []), (a,), {})).name for a in x))\n"
    )
    names = []
    for n in (1, 4):
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={n}",
                   GLIDESLOPE_EXECUTABLE_CACHE=str(tmp_path))  # fmt: skip
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        names.append(out.stdout.split())
    assert names[0][0] == names[1][0]  # device 0: the same file in both processes
    assert names[1][1] != names[1][0]  # device 1: another


def test_a_stored_program_that_has_run_can_still_be_replicated(cache):
    """A program stored in the folder and then run (the batch planner used on one device
    first) is replicated from its file: a float64 top-k, as the Newton starts', no longer
    serialises once it has run, and the program then gives the same numbers bit for bit."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from glideslope_jax import _jit, _replicas

    split = NamedSharding(Mesh(np.array(jax.devices()[:1]), ("batch",)), PartitionSpec("batch"))
    f = jax.jit(lambda x: jax.lax.top_k(-x, 3)[1].astype(x.dtype) + x[:3], out_shardings=split)
    x = jax.device_put(np.linspace(0.0, 1.0, 40)[::-1].copy(), split)
    compiled = _jit._compile(f.lower(x), ec.cache_key("top_k", ([], []), (x,), {}))
    want = np.asarray(compiled(x))
    again = _replicas.replicated(ec.serialized(compiled), jax.devices()[:1])
    np.testing.assert_array_equal(np.asarray(again(x)), want)
