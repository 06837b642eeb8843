"""Shared test set-up: one torch thread, the toy split, and the ``notebooks`` marker.

* Every test runs on one torch thread: the CI machine has two cores and is shared, and small
  convolutions run faster on one thread anyway.
* ``toy_splits``: the toy train / test files of :mod:`toy_data` (8 and 4 samples), written once
  per session and shared by the protocol, reproduce and widget tests.
* ``tiny_clip``: a small random CLIP and its tokenizer, for the prompt and text-embedding tests.
* Hypothesis (the property tests) runs derandomized: the same examples on every run.
* Every notebook cell that nbval collects is marked ``notebooks``; the tests that drive a real
  client (JupyterLab in a browser, nbgrader, SAM) mark themselves ``clients`` (``pytestmark``), so
  ``pytest -m "not notebooks and not clients"`` runs the unit tests alone; plain ``pytest`` runs
  everything.
"""
import pytest
import torch
from hypothesis import settings

from toy_data import make_toy_split

torch.set_num_threads(1)

# The property tests (tests/test_*_properties.py) draw the same examples on every run and every
# machine (derandomize, no example database), so CI is reproducible; deadline=None because a
# shared two-core machine makes single examples slow now and then.
settings.register_profile("openess", derandomize=True, database=None, deadline=None)
settings.load_profile("openess")


@pytest.fixture(scope="session")
def toy_splits(tmp_path_factory):
    """``{'dir', 'train', 'test'}``: toy sample files (train: 8 samples, seed 1; test: 4, seed 2)."""
    d = tmp_path_factory.mktemp("toy_splits")
    return {"dir": d, "train": make_toy_split(d / "train.h5", n=8, seed=1),
            "test": make_toy_split(d / "test.h5", n=4, seed=2)}


@pytest.fixture(scope="module")
def tiny_clip():
    """``(model, tokenizer)``: a randomly initialised bundled-teacher architecture, in eval mode."""
    from openess_lite.clip.teacher import build_teacher   # open_clip: only for the tests that use it
    model, tok = build_teacher("openess-synthetic-vit", seed=0)
    return model.eval(), tok


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.fspath.ext == ".ipynb":
            item.add_marker(pytest.mark.notebooks)
