"""Every committed notebook matches its jupytext source in notebooks/src/ (cell types and sources).

The sources are the files to edit; regenerate a notebook after editing its source with
``jupytext --to ipynb --output notebooks/NAME.ipynb notebooks/src/NAME.py`` (README, "The notebooks").
"""
from pathlib import Path

import jupytext
import nbformat
import pytest

pytestmark = pytest.mark.docs   # a committed document against its source: pytest -m "not docs" leaves it out

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"
SOURCES = NOTEBOOKS / "src"


def cells(nb):
    return [(c.cell_type, c.source) for c in nb.cells]


def test_every_notebook_has_a_source_and_every_source_a_notebook():
    notebooks = {p.stem for p in NOTEBOOKS.glob("*.ipynb")}
    sources = {p.stem for p in SOURCES.glob("*.py")}
    assert notebooks == sources, (f"notebooks without a source: {sorted(notebooks - sources)}; "
                                  f"sources without a notebook: {sorted(sources - notebooks)}")


@pytest.mark.parametrize("source", sorted(SOURCES.glob("*.py")), ids=lambda p: p.stem)
def test_notebook_is_in_sync_with_its_source(source):
    expected = cells(jupytext.read(source))
    committed = cells(nbformat.read(NOTEBOOKS / f"{source.stem}.ipynb", as_version=4))
    assert len(committed) == len(expected), (f"{source.stem}.ipynb has {len(committed)} cells, its source "
                                             f"{len(expected)}: regenerate it with jupytext")
    for k, (got, want) in enumerate(zip(committed, expected)):
        assert got == want, f"{source.stem}.ipynb cell {k} differs from notebooks/src/{source.name}: regenerate it"


def test_the_check_sees_a_changed_cell(tmp_path):
    source = sorted(SOURCES.glob("*.py"))[0]
    nb = jupytext.read(source)
    nb.cells[-1].source += "\n# edited"
    assert cells(nb) != cells(jupytext.read(source))
