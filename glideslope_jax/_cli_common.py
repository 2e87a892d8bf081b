"""What every ``glideslope`` command shares: float64 and the compile cache, the host-device
split, the compile note, the usage error and the JSON reader.

The command modules (:mod:`._cli`, :mod:`._batch_cli`, :mod:`._sample_cli`, :mod:`._trade_cli`,
:mod:`._montecarlo_cli`) import these from here, so no command module imports another one's
helpers back.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def split_host_devices():
    """One XLA host device per CPU core (at most 8) unless XLA_FLAGS already says how many.

    XLA runs one device's vmapped chunk on about one core, so a batch sharded over one host
    device per core uses the whole machine (about twice the throughput on two cores). Only
    the command-line tool (and the benchmarks, as it) does this, before JAX starts its CPU
    backend (call it before the first computation); a library user keeps their own setting.
    GLIDESLOPE_HOST_DEVICES=1 turns it off.
    """
    import os

    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    count = int(os.environ.get("GLIDESLOPE_HOST_DEVICES", min(cores, 8)))
    if count > 1:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={count}".strip()


_host_devices = split_host_devices
"""The old private name of :func:`split_host_devices`."""


def _x64():
    """float64 for every command, and a persistent XLA cache so that the planners compile once
    per machine rather than once per run (override with JAX_COMPILATION_CACHE_DIR), with the
    compiled planners kept whole beside it (:func:`executables_dir`). Returns the XLA cache
    folder in use."""
    import os

    import jax

    from ._executable_cache import enable_executable_cache

    jax.config.update("jax_enable_x64", True)
    if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        cache = os.path.join(os.path.expanduser("~"), ".cache", "glideslope_jax", "xla")
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    enable_executable_cache(executables_dir())
    return cache_dir()


def executables_dir():
    """Where the commands keep compiled planners whole (:mod:`glideslope_jax._executable_cache`:
    a second run loads them instead of tracing them again): GLIDESLOPE_EXECUTABLE_CACHE if
    set ("off" for none), else the XLA cache's folder with "-executables" appended; None
    without an XLA cache."""
    import os

    env = os.environ.get("GLIDESLOPE_EXECUTABLE_CACHE")
    if env:
        return None if env.lower() == "off" else env
    where = cache_dir()
    return None if where is None else str(where).rstrip("/\\") + "-executables"


def cache_dir():
    """The folder of XLA's persistent compilation cache as JAX uses it now (None if off)."""
    import jax

    return jax.config.jax_compilation_cache_dir or None


def compile_message(Ns, what="", buckets=False) -> str:
    """The line that tells the user the next call compiles the planner for the impulse counts
    ``Ns`` (an int or a list; or planner names such as "N<=10"), and where the compiled
    program is cached; ``what`` says which configuration, when not the default one.
    ``buckets``: Ns are the slot counts of mixed-N planners (each plans every N up to it)."""
    if isinstance(Ns, (list, tuple)) and Ns and all(isinstance(n, str) for n in Ns):
        names = list(Ns)
    else:
        Ns = sorted({int(n) for n in ([Ns] if isinstance(Ns, int) else Ns)})
        names = [f"N<={n}" for n in Ns] if buckets else ["N=" + ", ".join(map(str, Ns))]
    each = " each" if len(names) > 1 or (not buckets and "," in names[0]) else ""
    where = cache_dir()
    cached = f"cached in {where} afterwards" if where else "not cached: no JAX_COMPILATION_CACHE_DIR"
    # The Yamanaka-Ankersen planner (an eccentric target) compiles about three times longer.
    ecc = "eccentric" in what or any("eccentric" in n for n in names)
    est = "about 1-1.5 min" if ecc else "about 15-30 s"
    what = f"{what}; " if what else ""
    return f"compiling the planner for {', '.join(names)} ({what}{est}{each} the first time; {cached})"


def compile_note(Ns, what="", buckets=False):
    """Print :func:`compile_message` to stderr, before the first call of the planner."""
    print(compile_message(Ns, what, buckets), file=sys.stderr, flush=True)


def one_line(e) -> str:
    """An error's message on one line, whatever it held (every command's messages are one line)."""
    return " ".join(str(e).split())


class UsageError(ValueError):
    """Bad input file or argument: exit code 2 with a one-line message naming the field.

    The one error class of every command (``glideslope montecarlo``'s ``InputError`` is this
    class under its old name). A ValueError, as the library's input errors are.
    """


def _load_json(path):
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise UsageError(f"{path}: cannot read ({e.strerror})") from None
    return _parse_json(data, str(path))


def _parse_json(data: bytes, where: str):
    """JSON from bytes; a UsageError naming ``where`` for invalid UTF-8, malformed JSON, nesting
    too deep for the parser or an integer too long to read."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise UsageError(f"{where}: not valid UTF-8 (byte 0x{data[e.start]:02x} at offset {e.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise UsageError(f"{where}: malformed JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise UsageError(f"{where}: JSON nested too deeply to read") from None
    except ValueError as e:  # e.g. an integer literal with more digits than Python reads
        raise UsageError(f"{where}: unreadable JSON: {e}") from None
