"""The notebooks run top to bottom, write nothing into the repository, and are committed clean.

Every ``notebooks/*.ipynb`` must be committed without outputs and described in
notebooks/README.md. Notebooks 01-03 and 05 are executed here by nbclient in a fresh ``python3``
kernel (ipykernel from the running interpreter's environment, so the venv's tddob);
04_sweep is executed by tests/test_sweep.py. The kernel's working directory and its TMPDIR
are pytest temporary folders: whatever a notebook writes lands there (its
``tempfile.mkdtemp()`` folder included), and the test checks that the working directory
stays empty. The notebooks carry their own assert cells (eq. 24's M̂, the claim ids and
verdict vocabulary, TD DOB / STD DOB beating PD on the panda, predicted vs measured growth
rates within 20 %), so a change in the numbers fails the run, not only an exception.
"""

from __future__ import annotations

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))
OURS = ("01_reproduce_paper", "02_any_urdf", "03_stability", "05_robustness")
#: notebooks that end with a meshcat playback (an iframe whose srcdoc holds the whole viewer)
PLAYBACK = ("01_reproduce_paper", "02_any_urdf")
#: notebooks that write files (into a tempfile.mkdtemp() folder)
WRITES = ("01_reproduce_paper", "02_any_urdf")


def test_the_notebooks_exist() -> None:
    assert {p.stem for p in PATHS} >= set(OURS), [p.name for p in PATHS]
    assert (NOTEBOOKS / "README.md").is_file()
    readme = (NOTEBOOKS / "README.md").read_text(encoding="utf-8")
    for p in PATHS:
        assert p.name in readme, f"notebooks/README.md does not describe {p.name}"
    # the README's way to open them exists: the extra it names installs a front end
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]

    extra = tomllib.loads((NOTEBOOKS.parent / "pyproject.toml").read_text(encoding="utf-8"))[
        "project"]["optional-dependencies"]["notebooks"]
    assert "tddob[notebooks]" in readme and "jupyter lab" in readme
    assert any(d.startswith("jupyterlab") for d in extra), extra


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_committed_without_outputs(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    nb = nbformat.reads(text, as_version=4)
    nbformat.validate(nb)
    assert nb.metadata.get("kernelspec", {}).get("name") == "python3"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "a notebook without code"
    for i, cell in enumerate(code):
        assert cell.outputs == [], f"{path.name}: code cell {i} has outputs (strip them)"
        assert cell.execution_count is None, f"{path.name}: code cell {i} has an execution count"
    for marker in ("/work/", "/root/", "/tmp/"):  # machine-specific paths  # ok-path
        assert marker not in text, f"{path.name} contains {marker!r}"


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("path", [NOTEBOOKS / f"{n}.ipynb" for n in OURS], ids=OURS)
def test_notebook_runs(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = path.read_bytes()
    cwd = tmp_path / "cwd"
    tmp = tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))  # the kernel inherits it: mkdtemp() lands here
    nb = nbformat.reads(before.decode("utf-8"), as_version=4)
    # a deprecated API called by the notebook's own code is an error (issue 23: notebook 01
    # called inertia.safe_alpha): the warning's module is the kernel's __main__
    nb.cells.insert(0, nbformat.v4.new_code_cell(
        "import warnings\nwarnings.filterwarnings('error', category=DeprecationWarning, "
        "module='__main__')"))
    client = NotebookClient(nb, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(cwd)}})
    client.execute()  # raises CellExecutionError on the first failing cell

    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code)
    outputs = [o for c in code for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    shown = [o for o in outputs if o.output_type in ("display_data", "execute_result")]
    assert any("image/png" in o.data for o in shown), "no figure was displayed"
    if path.stem in PLAYBACK:
        html = [o.data["text/html"] for o in shown if "text/html" in o.data]
        assert any("<iframe" in h and "srcdoc" in h and "meshcat" in h for h in html), \
            "no self-contained meshcat playback was displayed"
    assert os.listdir(cwd) == [], f"it wrote into its working directory: {os.listdir(cwd)}"
    if path.stem in WRITES:
        written = [p for p in tmp.rglob("*") if p.is_file()]
        assert written, "the notebook's outputs did not go to its tempfile.mkdtemp() folder"
    assert path.read_bytes() == before  # executing never writes the notebook back
