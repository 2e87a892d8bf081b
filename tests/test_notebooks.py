"""The notebooks run top to bottom, and write_figures writes every figure.

Notebooks are executed with nbclient in a ``python3`` kernel. That kernelspec is the one
ipykernel bundles (or a ``python``/``python3`` argv), which jupyter_client starts with
``sys.executable``: the interpreter running pytest, so the kernel sees this environment's
glideslope_jax. A first test checks exactly that, so a misconfigured kernel fails loudly
instead of running the notebooks against another Python.
"""

import os
import sys
from pathlib import Path

import pytest

import glideslope_jax as gs
from glideslope_jax._figures import FIGURES, write_figures
from glideslope_jax._pipeline import plan

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
TIMEOUT = 600  # s per cell

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")


# The kernel runs as a user's would: with JAX's standard promotion rules (conftest sets strict
# ones for this process and its subprocesses; a notebook's own optax steps need standard).
_STRICT = ("JAX_NUMPY_DTYPE_PROMOTION", "JAX_NUMPY_RANK_PROMOTION")


def _run(nb, cwd):
    client = nbclient.NotebookClient(
        nb, timeout=TIMEOUT, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}
    )
    saved = {k: os.environ.pop(k) for k in _STRICT if k in os.environ}
    try:
        client.execute()  # the kernel starts with the environment of this moment
    finally:
        os.environ.update(saved)
    return nb


def _stream_text(cell):
    return "".join(o.get("text", "") for o in cell.get("outputs", []) if o.get("output_type") == "stream")


def test_kernel_is_this_interpreter(tmp_path):
    # sys.prefix tells environments apart even where their interpreters are symlinks to one binary.
    src = "import sys; print(sys.prefix); import glideslope_jax; print(glideslope_jax.__file__)"
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(src)])
    _run(nb, tmp_path)
    prefix, module = _stream_text(nb.cells[0]).strip().splitlines()
    assert prefix == sys.prefix
    assert Path(module).resolve() == Path(gs.__file__).resolve()


def test_notebooks_found():
    names = [p.name for p in NOTEBOOKS]
    assert "01_reproduce_paper.ipynb" in names and "02_gradient_refinement.ipynb" in names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path):
    nb = nbformat.read(path, as_version=4)
    # Stored without outputs: the repository holds sources, not results.
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), f"{path.name} has outputs"
    first = next(c for c in nb.cells if c.cell_type == "code")
    assert 'jax.config.update("jax_enable_x64", True)' in first.source
    _run(nb, path.parent)  # raises CellExecutionError, with the cell and traceback, on failure
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.get("output_type") == "error"]
    assert not errors


@pytest.fixture(scope="module")
def planned():
    # The PlanResult write_figures documents, plan(paper_approach(), 6): test_solver's planner
    # too, so one of the two loads it (the executable cache) instead of compiling its own.
    return plan(gs.paper_approach(), 6)


def test_write_figures_writes_every_png(tmp_path, planned):
    written = write_figures(tmp_path / "figs", planned)
    assert written == list(FIGURES)
    for name in written:
        data = (tmp_path / "figs" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert len(data) > 20_000, f"{name}: only {len(data)} bytes"
