"""A run's identity: what a resume (and ``openess reproduce``'s reuse of ``OUT/checkpoints/``) must match.

Its config, and the inputs its checkpoint records: the train split and samples, the teachers, the
frame teacher, the superpixel count, the teacher cache and (``openess reproduce``) the test split.
A checkpoint of other inputs is refused with one line naming it and the differing field; the same
inputs resume exactly as before; a checkpoint that records no inputs (written before they were
recorded) still resumes.
"""
import json
import warnings
from dataclasses import replace

import pytest
import torch

from openess_lite import cache as C
from openess_lite import cli
from openess_lite import distill_data as DD
from openess_lite import train as T
from openess_lite import train_config as TC
from toy_data import make_toy_split, reproduce_on_toy_splits, toy_teachers


@pytest.fixture(scope="module")
def two_splits(tmp_path_factory):
    """Two toy splits of the same file name in two folders, their caches, and one at another M."""
    d = tmp_path_factory.mktemp("identity")
    (d / "a").mkdir(), (d / "b").mkdir()
    a = make_toy_split(d / "a" / "toy.h5", n=6, seed=5, events_per_sample=100)
    b = make_toy_split(d / "b" / "toy.h5", n=4, seed=6, events_per_sample=100)
    teachers = toy_teachers()
    params = C.CacheParams(n_superpixels=8)
    build = lambda split, name, p=params: C.build_cache(split, d / name, p, teachers=teachers,  # noqa: E731
                                                        progress=False)
    return {"a": a, "b": b, "cache_a": build(a, "a.h5"), "cache_b": build(b, "b.h5"),
            "cache_a_m6": build(a, "a_m6.h5", C.CacheParams(n_superpixels=6)), "dir": d}


def config(path, steps=2):
    return TC.TrainConfig(steps=steps, batch_size=2, warmup_steps=1, feat_dim=8, f2e_dim=8,
                          network_kwargs={"base": 4, "levels": 2}, checkpoint=str(path))


def test_a_checkpoint_of_another_split_or_superpixel_count_is_refused(two_splits, tmp_path):
    data_a = DD.load_distill_data(two_splits["a"], two_splits["cache_a"], progress=False)
    cfg = config(tmp_path / "run.pt")
    first = T.train(cfg, data_a, progress=False)
    before = (tmp_path / "run.pt").read_bytes()
    data_b = DD.load_distill_data(two_splits["b"], two_splits["cache_b"], progress=False)
    with pytest.raises(ValueError, match=r"checkpoint .*run\.pt belongs to another run \(train_split: .*'sha256'.*; "
                                         r"delete it or choose another checkpoint path \(openess reproduce: another --out\)"):
        T.train(cfg, data_b, progress=False)
    data_m6 = DD.load_distill_data(two_splits["a"], two_splits["cache_a_m6"], progress=False)
    with pytest.raises(ValueError, match=r"superpixels: 8 in the checkpoint, 6 now"):
        T.train(cfg, data_m6, progress=False)
    held_out = data_a.subset(torch.arange(4))                      # another set of samples of the same split
    with pytest.raises(ValueError, match=r"train_samples: \{'count': 6"):
        T.train(cfg, held_out, progress=False)
    assert (tmp_path / "run.pt").read_bytes() == before              # refused: nothing written or moved
    again = T.train(cfg, data_a, progress=False)                     # the same inputs: resumed, as before
    assert again.resumed_from == 2 and again.history == first.history


def test_streaming_and_in_memory_data_have_the_same_identity(two_splits):
    memory = DD.load_distill_data(two_splits["a"], two_splits["cache_a"], progress=False)
    stream = DD.StreamingDistillData(two_splits["a"], two_splits["cache_a"])
    assert memory.identity() == stream.identity()
    assert set(memory.identity()) == {"train_split", "train_samples", "teachers", "frame_teacher", "superpixels",
                                      "teacher_cache"}
    assert memory.identity()["frame_teacher"] == "ssl"


def test_a_checkpoint_without_recorded_inputs_still_resumes(two_splits, tmp_path):
    data_a = DD.load_distill_data(two_splits["a"], two_splits["cache_a"], progress=False)
    cfg = config(tmp_path / "old.pt", steps=3)
    T.train(cfg, data_a, progress=False, stop_after=2)
    ckpt = torch.load(tmp_path / "old.pt", weights_only=False)
    del ckpt["inputs"]                                              # as written before inputs were recorded
    torch.save(ckpt, tmp_path / "old.pt")
    fresh = T.train(replace(cfg, checkpoint=str(tmp_path / "fresh.pt")), data_a, progress=False)
    resumed = T.train(cfg, data_a, progress=False)
    assert resumed.resumed_from == 2 and resumed.history == fresh.history


def test_cache_of_another_split_with_the_same_name_is_refused(two_splits, capsys):
    """``--cache`` of a 6-sample split given for a 4-sample one of the same name: refused, both named."""
    problem = (rf"teacher cache {two_splits['cache_a']} was made for toy\.h5 \(sha256 \w+, 6 rows\), not for "
               rf"{two_splits['b']} \(sha256 \w+, 4 samples\)")
    with pytest.raises(ValueError, match=problem):
        DD.StreamingDistillData(two_splits["b"], two_splits["cache_a"])
    with pytest.raises(ValueError, match=problem):
        DD.load_distill_data(two_splits["b"], two_splits["cache_a"], progress=False)
    with pytest.raises(ValueError, match=problem):
        cli.main(["train", "--data", str(two_splits["b"]), "--cache", str(two_splits["cache_a"]), "--steps", "1",
                  "--batch-size", "2", "--no-progress", "--threads", "1"])


# --- openess reproduce into the same --out ---------------------------------------------------


def reproduce(train, test, out, cache, monkeypatch, *options):
    monkeypatch.setenv("OPENESS_CACHE_DIR", str(cache))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cli.main(["reproduce", "--data", str(train), "--test", str(test), "--steps", "2", "--superpixels",
                         "8", *options, "--out", str(out), "--no-progress", "--threads", "1"])


def test_reproduce_into_the_same_out_refuses_other_inputs_and_reuses_the_same(toy_splits, tmp_path, monkeypatch):
    out, run = reproduce_on_toy_splits(toy_splits, tmp_path, monkeypatch)
    checkpoints = sorted(out.glob("checkpoints/*.pt"))
    stamps = {p: p.read_bytes() for p in checkpoints}
    other = make_toy_split(tmp_path / "small" / "train.h5", n=6, seed=9)
    other_test = make_toy_split(tmp_path / "small" / "test.h5", n=4, seed=10)
    cache = tmp_path / "cache"
    for train, test, options, field in [
        (other, other_test, (), "train_split"),                                  # other data, same file names
        (toy_splits["train"], other_test, (), "test_split"),                     # another test split
        (toy_splits["train"], toy_splits["test"], ("--frame-teacher", "dense"), "frame_teacher"),
        (toy_splits["train"], toy_splits["test"], ("--superpixels", "6"), "superpixels"),
    ]:
        with pytest.raises(ValueError, match=rf"checkpoint {out}/checkpoints/frame2voxel_\w+_seed0\.pt belongs to "
                                             rf"another run \(.*{field}: .* now.*another --out"):
            reproduce(train, test, out, cache, monkeypatch, *options)
    assert {p: p.read_bytes() for p in checkpoints} == stamps                # nothing trained over them
    before = json.loads((out / "summary.json").read_text())
    assert reproduce(toy_splits["train"], toy_splits["test"], out, cache, monkeypatch) == 0   # the same inputs
    assert json.loads((out / "summary.json").read_text()) == before
    assert {p: p.read_bytes() for p in checkpoints} == stamps                # reused, not retrained


def test_openess_train_resumes_only_its_own_data(toy_splits, tmp_path, monkeypatch):
    """``openess train --checkpoint`` of a run on another split (same file name): refused, not resumed."""
    monkeypatch.setenv("OPENESS_CACHE_DIR", str(tmp_path / "cache"))
    ckpt = tmp_path / "run.pt"
    other = make_toy_split(tmp_path / "other" / "train.h5", n=6, seed=11)

    def train(data, *options):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return cli.main(["train", "--data", str(data), "--steps", "2", "--batch-size", "2", *options,
                             "--checkpoint", str(ckpt), "--no-progress", "--threads", "1"])
    assert train(toy_splits["train"], "--stop-after", "1") == 0 and T.load_checkpoint(ckpt)["step"] == 1
    with pytest.raises(ValueError, match=rf"checkpoint {ckpt} belongs to another run \(train_split: "):
        train(other)
    assert train(toy_splits["train"]) == 0 and T.load_checkpoint(ckpt)["step"] == 2     # its own data: resumed
