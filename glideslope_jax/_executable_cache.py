"""Compiled planners kept on disk whole, so a later process skips tracing them too.

JAX's persistent compilation cache (``JAX_COMPILATION_CACHE_DIR``) skips XLA's compile, but
its key is the lowered program, so every process still traces and lowers each planner first:
for ``glideslope plan`` about 13 of its 18 s with a filled XLA cache, for a mixed-N batch
about 25 s. This cache stores the compiled executable itself
(``jax.experimental.serialize_executable``) under a key made of everything the program is
built from: the package's own source, the versions of Python, jax, jaxlib, numpy and optax,
the backend, the kinds of device and ``XLA_FLAGS`` (less the host device count), the JAX
settings that change a trace, the program's name and static settings, and each argument's
shape, dtype, weak type, sharding and devices. Any
change gives another key, never a stale program; a program whose static settings have no
stable text (an object printed with its address) is not cached.

Off unless switched on: :func:`enable_executable_cache` (or ``GLIDESLOPE_EXECUTABLE_CACHE``
set to a folder; ``off`` keeps it off, in the command-line tool too). The command-line tool
switches it on beside its XLA cache. A program that opts in (``jit(..., cache_key=...)``)
then loads from the folder when it can; nothing else changes, and a file that cannot be
read is compiled again and replaced. Processes that share the folder compile each program
once: one that wants a program another is compiling waits for it and loads it
(:func:`claim`, a POSIX file lock beside the file).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import re
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

_ENV = os.environ.get("GLIDESLOPE_EXECUTABLE_CACHE", "")
_STATE = {"dir": None if _ENV.lower() in ("", "off") else _ENV, "source": None}
_LOADED: dict = {}
# Programs that can be loaded for several devices (glideslope_jax._replicas), by id: each one
# beside its serialised form, or the name of the file it was stored in or loaded from.
_MOVABLE: dict = {}
# JAX settings that change what a trace produces (dtypes, promotion, random bits, precision).
_CONFIGS = (
    "jax_enable_x64",
    "jax_numpy_dtype_promotion",
    "jax_numpy_rank_promotion",
    "jax_default_matmul_precision",
    "jax_default_prng_impl",
    "jax_threefry_partitionable",
    "jax_enable_custom_prng",
)


def enable_executable_cache(directory) -> Path | None:
    """Keep compiled planners in ``directory`` (created if missing), or stop with None.

    With it, the second process to plan the same kind of problem (same N, configuration,
    devices and settings) loads the compiled program in about a second instead of tracing
    and compiling it. The folder can be deleted at any time.

    >>> import tempfile
    >>> enable_executable_cache(tempfile.mkdtemp()) is not None
    True
    >>> enable_executable_cache(None) is None
    True
    """
    _STATE["dir"] = None if directory is None else str(directory)
    _LOADED.clear()
    return None if directory is None else Path(directory)


def executable_cache_dir() -> Path | None:
    """The folder :func:`enable_executable_cache` set, or None when the cache is off."""
    return None if _STATE["dir"] is None else Path(_STATE["dir"])


def _source_hash() -> str:
    # The package's own code: an edited module gives every program a new key.
    if _STATE["source"] is None:
        h = hashlib.sha256()
        pkg = Path(__file__).resolve().parent
        for path in sorted(pkg.rglob("*.py")):
            h.update(path.relative_to(pkg).as_posix().encode())
            h.update(path.read_bytes())
        _STATE["source"] = h.hexdigest()
    return _STATE["source"]


def _environment() -> str:
    import jaxlib

    try:
        import optax

        optax_version = optax.__version__
    except ImportError:  # a dependency, but the key should not need it
        optax_version = "-"
    d0 = jax.devices()[0]
    platform = (d0.platform, getattr(d0.client, "platform_version", None))
    # The kinds of device, not how many: a program's own devices are in its arguments'
    # names (_leaf_signature), so the batch planner compiled for device 0 of a one-device
    # process is the one a process with 2 or 4 host devices loads for all of them.
    devices = sorted({(d.platform, d.device_kind) for d in jax.devices()})
    configs = [(name, getattr(jax.config, name, None)) for name in _CONFIGS]
    return repr(
        (
            _source_hash(), sys.version, jax.__version__, jaxlib.__version__, np.__version__, optax_version,
            platform, devices, jax.process_count(), jax.process_index(), _xla_flags(), configs,
        )
    )  # fmt: skip


def _xla_flags() -> str:
    # XLA_FLAGS as this process's backend read them: the first time a key is made (after
    # jax.devices() has started the backend). A later change of the variable (the
    # command-line tool's split_host_devices, called in a process whose backend has
    # started, as the CLI tests do in a pytest worker) changes no device and no option, and
    # must not rename every program: that process would compile again what the others
    # (and it, before) had stored.
    if "xla_flags" not in _STATE:
        # Less the host device count, which changes no compiled code (see _environment).
        flags = re.sub(r"--xla_force_host_platform_device_count=\S*", "", os.environ.get("XLA_FLAGS", ""))
        _STATE["xla_flags"] = " ".join(flags.split())
    return _STATE["xla_flags"]


def _leaf_signature(x):
    sharding = getattr(x, "sharding", None)
    committed = getattr(x, "_committed", None)
    if isinstance(x, (bool, int, float, complex)):
        return ("py", type(x).__name__)
    aval = jax.typeof(x)
    # A sharding's text names its mesh's shape, not its devices: the same program on another
    # device is another program (it is loaded onto the devices it was compiled for).
    devices = sorted(d.id for d in getattr(sharding, "device_set", ()))
    return (str(aval), getattr(aval, "weak_type", None), type(x).__name__, repr(sharding), devices, committed)


def cache_key(program: str, statics, args, kwargs) -> str | None:
    """The text that names a program call in this process, or None when it cannot be keyed
    stably (or runs in a multi-process job); its file's name adds the environment
    (:func:`load_or_compile`, only when the program is not in memory yet).

    ``program``: the program's name and build settings (text). ``statics``: the call's
    static arguments. ``args, kwargs``: its traced arguments."""
    if jax.process_count() > 1:  # a multi-controller job's programs are compiled afresh
        return None
    leaves, tree = jax.tree_util.tree_flatten((args, kwargs))
    text = repr((program, statics, str(tree), [_leaf_signature(x) for x in leaves]))
    if " at 0x" in text:  # an address: the next process would never find it
        return None
    return text


def _device_ids(compiled):
    # The devices the program runs on, in its order (a one-device program would otherwise be
    # loaded onto every device of the process).
    leaves = jax.tree_util.tree_leaves((compiled.input_shardings, compiled.output_shardings))
    for sharding in leaves:
        assignment = getattr(sharding, "_device_assignment", None)
        if assignment:
            return [d.id for d in assignment]
    raise ValueError("a program without device placement")


def _file(text) -> Path:
    return Path(_STATE["dir"]) / f"{hashlib.sha256((_environment() + text).encode()).hexdigest()}.exe"


def load(text):
    """The compiled program for ``text`` (:func:`cache_key`) from memory or the folder, or None."""
    compiled = _LOADED.get(text)
    if compiled is None:
        from jax.experimental import serialize_executable as se

        try:
            payload, in_tree, out_tree, ids = pickle.loads(_file(text).read_bytes())
            by_id = {d.id: d for d in jax.devices()}
            compiled = se.deserialize_and_load(payload, in_tree, out_tree, execution_devices=[by_id[i] for i in ids])
        except Exception:  # missing, truncated, or from another build
            return None
        _LOADED[text] = compiled
        # A loaded program serialises without its kernels: it is replicated from the file's bytes.
        _MOVABLE[id(compiled)] = (compiled, text)
    return compiled


def store(text, compiled):
    """Keep ``compiled`` for ``text`` in memory and in the folder (a file that cannot be
    written is skipped: the program still runs). It must come from a compile that JAX's
    persistent cache did not serve (:func:`no_persistent_cache`)."""
    _LOADED[text] = compiled
    from jax.experimental import serialize_executable as se

    try:
        path = _file(text)
        path.parent.mkdir(parents=True, exist_ok=True)
        entry = _MOVABLE.get(id(compiled))
        kept = entry is not None and entry[0] is compiled and isinstance(entry[1], tuple)
        serialized = entry[1] if kept else se.serialize(compiled)
        blob = pickle.dumps((*serialized, _device_ids(compiled)))
        # Written aside and renamed, so a reader in another process never sees half.
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(blob)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        # Serialised before it ran: it can be replicated from its file later, even after it
        # has run (a planner used on one device first, then on several).
        _MOVABLE[id(compiled)] = (compiled, text)
    except Exception:  # a read-only or full disk
        pass


def keep_movable(compiled):
    """Keep ``compiled``, compiled here (not loaded by JAX's persistent cache, whose CPU
    programs serialise without their kernels), serialised for :func:`serialized`: now, before it
    runs (a CPU program with a float64 sort, the Newton starts' top-k, no longer serialises
    once it has run)."""
    from jax.experimental import serialize_executable as se

    if id(compiled) not in _MOVABLE:
        try:
            _MOVABLE[id(compiled)] = (compiled, se.serialize(compiled))
        except Exception:  # then the planner split over the devices runs instead
            pass


def serialized(compiled):
    """``compiled``'s serialised form, as :func:`glideslope_jax._replicas.replicated` loads it:
    kept from its compile (:func:`keep_movable`) or read again from its file. ValueError for any other program (one
    loaded by JAX's persistent cache serialises without its kernels, and would fail when run)."""
    entry = _MOVABLE.get(id(compiled))
    if entry is None or entry[0] is not compiled:
        raise ValueError("a program that was not compiled or loaded here cannot be replicated")
    if isinstance(entry[1], str):  # loaded from the folder: its file's bytes, read again
        return pickle.loads(_file(entry[1]).read_bytes())[:3]
    return entry[1]


def forget(compiled):
    """Drop this process's references to ``compiled`` (kept programs; its file stays): a
    one-device program that :func:`glideslope_jax._replicas.replicated` loads again for every
    device."""
    for text in [t for t, c in _LOADED.items() if c is compiled]:
        del _LOADED[text]
    _MOVABLE.pop(id(compiled), None)


@contextlib.contextmanager
def no_persistent_cache():
    """JAX's persistent compilation cache off for the compiles inside (yields False where
    this jax cannot be kept out of its own cache: then nothing compiled may be stored).

    A CPU executable that XLA's cache has loaded serialises without its kernels (its next
    load fails with "Function ... not found"), so a program written here is compiled anew.
    """
    try:
        from jax._src import compilation_cache as cc

        saved = cc._cache_checked, cc._cache_used
    except (ImportError, AttributeError):
        yield False
        return
    cc._cache_checked, cc._cache_used = True, False
    try:
        yield True
    finally:
        cc._cache_checked, cc._cache_used = saved


CLAIM_WAIT = 600.0
"""Seconds a process waits for another one's compile of the same program (:func:`claim`)
before it compiles the program itself."""


def claim(text, wait=None):
    """Claim the compile of the program for ``text`` (:func:`cache_key`) among the processes
    that share the folder: (lock, compiled). Pytest workers, Dask workers or two command-line
    runs that want the same program at once would otherwise each trace and compile it.

    ``compiled``: the program, when another process stored it while this one waited (then
    there is nothing to compile and ``lock`` is None). Else ``lock`` is held (or None where
    no lock can be taken: no ``fcntl``, an unwritable folder, or ``wait`` seconds passed) and
    this process compiles, stores and then :func:`release`s it. A lock dies with its
    process, so a killed compile holds no one up."""
    try:
        import fcntl
    except ImportError:  # not POSIX: every process compiles for itself, as before
        return None, None
    try:
        path = _file(text).with_suffix(".lock")
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
    except OSError:
        return None, None
    deadline = time.monotonic() + (CLAIM_WAIT if wait is None else wait)
    waited = False
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if time.monotonic() > deadline:
                os.close(fd)
                return None, None
            waited = True
            time.sleep(0.05)
        except OSError:
            os.close(fd)
            return None, None
    compiled = load(text) if waited else None
    if compiled is not None:
        release(fd)
        return None, compiled
    return fd, None


def release(lock):
    """Give up a lock from :func:`claim` (None: nothing to give up)."""
    if lock is None:
        return
    import fcntl

    try:
        fcntl.flock(lock, fcntl.LOCK_UN)
    finally:
        os.close(lock)


def load_or_compile(jitted, key, args, kwargs, dyn_args, dyn_kwargs):
    """Call the compiled program for ``key`` (:func:`cache_key`): from memory, else from the
    folder, else lowered and compiled here (and written there). ``jitted``: the jax.jit
    function; args/kwargs: the full call; dyn_args/dyn_kwargs: without the static ones."""
    fresh = key not in _LOADED
    compiled = load(key)
    if compiled is None:
        lock, compiled = claim(key)
    if compiled is None:
        try:
            compiled = _fresh_compile(jitted, args, kwargs)
            if compiled is None:  # this jax cannot be kept out of its own cache: plain jit
                return jitted(*args, **kwargs)
            store(key, compiled)
        finally:
            release(lock)
    elif fresh:
        try:
            return compiled(*dyn_args, **dyn_kwargs)
        except jax.errors.JaxRuntimeError:  # a file that loads but cannot run
            _LOADED.pop(key, None)
            _file(key).unlink(missing_ok=True)
            return load_or_compile(jitted, key, args, kwargs, dyn_args, dyn_kwargs)
    return compiled(*dyn_args, **dyn_kwargs)


def _fresh_compile(jitted, args, kwargs):
    """Lower and compile without JAX's persistent cache (None if that cannot be done)."""
    with no_persistent_cache() as off:
        return jitted.lower(*args, **kwargs).compile() if off else None
