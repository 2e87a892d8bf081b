"""Every docstring example of the package runs and prints what it says (each one a test, so
the pytest workers share them)."""

import doctest
import importlib
import pkgutil

import pytest

import glideslope_jax

_FINDER = doctest.DocTestFinder(exclude_empty=True)


def _examples():
    for info in pkgutil.iter_modules(glideslope_jax.__path__):
        module = importlib.import_module(f"glideslope_jax.{info.name}")
        for test in _FINDER.find(module, module.__name__):
            # A re-exported function is found once, in the module that defines it.
            if test.examples and test.name.startswith(module.__name__ + "."):
                yield pytest.param(test, id=test.name.removeprefix("glideslope_jax."))


@pytest.mark.parametrize("test", list(_examples()))
def test_docstring_example(test):
    # An example may switch the executable cache (enable_executable_cache's does): the
    # suite's own is put back, whatever the example left.
    cache = glideslope_jax.executable_cache_dir()
    try:
        runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
        runner.run(test, out=lambda s: print(s, end=""))
    finally:
        glideslope_jax.enable_executable_cache(cache)
    assert runner.failures == 0, f"{test.name}: see the output above"
