"""No checkpoint, exported model, frame teacher or recipe checkpoint can run code when the kit reads it.

A planted file holds a payload whose ``__reduce__`` creates a marker file when unpickled (what any
``torch.load(..., weights_only=False)`` would do). Every reader of the kit, through the API and
through the commands, must refuse it with one error that names the file and says what to do,
leave the file where it is, and never create the marker.
"""
import gzip
import io
import pickle
import warnings
from pathlib import Path

import pytest
import torch

from openess_lite import DATA_DIR, cli
from openess_lite import cache as C
from openess_lite import distill_data as DD
from openess_lite import train as T
from openess_lite import train_config as TC
from openess_lite.clip.load import teacher_file_meta
from openess_lite.models import load_model
from openess_lite.models.e2vid import load_e2vid
from openess_lite.models.frame_encoder import load_frame_teacher
from openess_lite.models.recon_net import load_recon_net
from openess_lite.recipes.frame_teacher import export_frame_teacher
from openess_lite.recipes.teacher import export_teacher
from openess_lite.safe_io import (CorruptFileError, ForeignFileError, UnsafeFileError, load_or_set_aside,
                                  load_torch_file)

from toy_data import make_toy_split, reproduce_on_toy_splits, toy_teachers


class WritesMarker:
    """Unpickled, it calls ``open(marker, "w")``: the file appears only if the pickle ran."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def plant(path, marker, fmt="zip") -> Path:
    """A checkpoint-shaped dict with the payload inside, in one of the formats torch.load reads."""
    obj = {"format": "openess-lite-train/1", "config": {}, "step": 1, "model": WritesMarker(marker),
           "state_dict": {}, "moco": {}}
    path = Path(path)
    if fmt == "zip":
        torch.save(obj, path)
    elif fmt == "legacy":
        torch.save(obj, path, _use_new_zipfile_serialization=False)
    elif fmt.startswith("pickle"):
        path.write_bytes(pickle.dumps(obj, protocol=int(fmt[-1])))
    elif fmt == "gzip":
        buf = io.BytesIO()
        torch.save(obj, buf)
        path.write_bytes(gzip.compress(buf.getvalue()))
    return path


@pytest.fixture
def planted(tmp_path):
    marker = tmp_path / "MARKER"
    path = plant(tmp_path / "evil.pt", marker)
    yield {"path": path, "marker": marker, "bytes": path.read_bytes()}
    assert not marker.exists(), "the planted pickle ran"


def assert_refused(err, planted):
    msg = str(err.value)
    assert isinstance(err.value, UnsafeFileError) and isinstance(err.value, ValueError)
    assert not isinstance(err.value, CorruptFileError)          # never set aside or rebuilt as if it were ours
    assert str(planted["path"]) in msg and "delete it or move it away" in msg
    assert "`io.open`" in msg or "`builtins.open`" in msg                # what it would have called
    assert not planted["marker"].exists()
    assert planted["path"].read_bytes() == planted["bytes"]      # left where it was, unchanged
    assert not planted["path"].with_name(planted["path"].name + ".corrupt").exists()


def test_the_payload_runs_without_weights_only(tmp_path):
    """The planted file is a real attack: read as torch read it by default before 2.6, it runs."""
    marker = tmp_path / "MARKER"
    torch.load(plant(tmp_path / "evil.pt", marker), weights_only=False)
    assert marker.exists()


@pytest.mark.parametrize("fmt", ["zip", "legacy", "pickle2", "pickle4", "gzip"])
def test_load_torch_file_refuses_every_format(tmp_path, fmt):
    marker = tmp_path / "MARKER"
    path = plant(tmp_path / f"evil_{fmt}.pt", marker, fmt)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                           # torch's note on pickle protocol 4
        with pytest.raises(UnsafeFileError, match=rf"training checkpoint .*evil_{fmt}\.pt is a pickle that "
                                                  r"would import or call `(io|builtins)\.open`.*rerun"):
            load_torch_file(path, "training checkpoint", "rerun")
    assert not marker.exists()


def test_every_bundled_file_loads_with_weights_only():
    for name in ("openess_voxel.pt", "frame_teacher_ssl.pt", "recon_net.pt", "teacher_dense.pt", "teacher_vit.pt"):
        assert isinstance(load_torch_file(DATA_DIR / name, "bundled file", "restore it"), dict), name


@pytest.mark.parametrize("reader", [
    load_model, T.load_checkpoint, load_frame_teacher, load_recon_net, load_e2vid, teacher_file_meta,
    lambda p: export_teacher(p, "openess-synthetic-dense", dest=p.with_name("out.pt")),
    lambda p: export_frame_teacher(p, dest=p.with_name("out.pt")),
    # the recipes' resume (train-teacher, train-frame-teacher, train-recon) and train.train's
    lambda p: load_or_set_aside(p, lambda q: load_torch_file(q, "teacher training checkpoint", "it cannot be "
                                                             "resumed"), "training"),
    lambda p: load_or_set_aside(p, T.load_checkpoint, "training run"),
], ids=["load_model", "load_checkpoint", "load_frame_teacher", "load_recon_net", "load_e2vid", "teacher_file_meta",
        "export_teacher", "export_frame_teacher", "recipe_resume", "train_resume"])
def test_every_reader_refuses_the_planted_pickle(planted, reader):
    with pytest.raises(UnsafeFileError) as err:
        reader(planted["path"])
    assert_refused(err, planted)
    assert not planted["path"].with_name("out.pt").exists()


@pytest.fixture(scope="module")
def toy_data(tmp_path_factory):
    d = tmp_path_factory.mktemp("toy_cache")
    split = make_toy_split(d / "toy.h5", n=4, seed=5, events_per_sample=100)
    path = C.build_cache(split, d / "cache.h5", C.CacheParams(n_superpixels=8), teachers=toy_teachers(),
                         progress=False)
    return {"split": split, "cache": path, "data": DD.load_distill_data(split, path, "frame2voxel", progress=False)}


TINY = dict(steps=2, batch_size=2, warmup_steps=1, feat_dim=8, f2e_dim=8, network_kwargs={"base": 4, "levels": 2})


@pytest.mark.parametrize("field", ["checkpoint", "init_from"])
def test_training_refuses_a_planted_resume_or_init_checkpoint(planted, toy_data, field):
    """train.train resuming (``checkpoint``), and fine-tuning or ``init_from`` another run's weights."""
    cfg = TC.TrainConfig(**TINY, **{field: str(planted["path"])})
    with pytest.raises(UnsafeFileError) as err:
        T.train(cfg, toy_data["data"], progress=False)
    assert_refused(err, planted)


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_openess_train_checkpoint_refuses_a_planted_pickle(planted, toy_data, capsys):
    argv = ["train", "--data", str(toy_data["split"]), "--cache", str(toy_data["cache"]), "--steps", "2",
            "--batch-size", "2", "--checkpoint", str(planted["path"]), "--no-progress"]
    assert cli.main(argv, one_line_errors=True) == 2
    line = one_line(capsys)
    assert line.startswith("openess train: error: training checkpoint ") and str(planted["path"]) in line
    assert "delete it or move it away" in line
    with pytest.raises(UnsafeFileError) as err:                     # --debug: the exception itself
        cli.main(["--debug", *argv], one_line_errors=True)
    assert_refused(err, planted)


def test_openess_reproduce_refuses_a_planted_checkpoint_in_out(toy_splits, tmp_path, monkeypatch, capsys):
    out, _ = reproduce_on_toy_splits(toy_splits, tmp_path, monkeypatch)
    marker = tmp_path / "MARKER"
    checkpoints = sorted((out / "checkpoints").glob("*.pt"))
    assert checkpoints
    for path in checkpoints:                 # someone replaced the run's checkpoints with their own files
        plant(path, marker)
    before = {p: p.read_bytes() for p in checkpoints}
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main(["reproduce", "--data", str(toy_splits["train"]), "--test", str(toy_splits["test"]),
                         "--steps", "2", "--superpixels", "8", "--out", str(out), "--no-progress", "--threads", "1"],
                        one_line_errors=True)
    assert code == 2
    line = one_line(capsys)
    assert line.startswith("openess reproduce: error: training checkpoint ") and "checkpoints" in line
    assert "would import or call `io.open`" in line or "would import or call `builtins.open`" in line
    assert not marker.exists()
    assert {p: p.read_bytes() for p in checkpoints} == before and not list(out.glob("checkpoints/*.corrupt"))


def test_a_file_that_is_not_a_checkpoint_is_refused_and_left_in_place(toy_data, tmp_path):
    """An HDF5 split or a text file at a run's checkpoint path is not set aside as '.corrupt' (it is
    not the kit's to move) and no checkpoint is written over it; a truncated checkpoint still is."""
    split_bytes = Path(toy_data["split"]).read_bytes()
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    for path, kind in ((toy_data["split"], "an HDF5 file"), (notes, "a text file"), (tmp_path, "a folder")):
        cfg = TC.TrainConfig(**TINY, checkpoint=str(path))
        with pytest.raises(ForeignFileError, match=rf"{Path(path).name} is {kind}"):
            T.train(cfg, toy_data["data"], progress=False)
    assert Path(toy_data["split"]).read_bytes() == split_bytes and notes.read_text() == "my notes\n"
    assert not list(tmp_path.glob("*.corrupt")) and not list(Path(toy_data["split"]).parent.glob("*.corrupt"))


def test_clip_load_refuses_a_planted_weights_file(planted):
    """Weights for an open_clip architecture go through open_clip's loader (weights_only=True too)."""
    from openess_lite import clip
    with pytest.raises(UnsafeFileError) as err:
        clip.load("openess-synthetic-dense", pretrained=str(planted["path"]))      # the bundled teacher's check
    assert_refused(err, planted)
    with pytest.raises(UnsafeFileError) as err:
        clip.load("RN50", pretrained=str(planted["path"]))
    assert_refused(err, planted)
