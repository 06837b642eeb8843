"""A study's pre-training is reused only when it was trained on the same split.

``experiments.finetune.pretrain`` returns a finished checkpoint of the same config without loading
the data (a study resumes in seconds); the split it was trained on is recorded in the checkpoint
(``inputs``), and a finished checkpoint of another split is refused, never reused.
"""
import warnings

import pytest

from openess_lite import cache as C
from openess_lite import distill_data as DD
from openess_lite.experiments.finetune import pretrain
from toy_data import make_toy_split, toy_teachers

ARCH = dict(feat_dim=8, f2e_dim=8, network_kwargs={"base": 4, "levels": 2}, batch_size=2, warmup_steps=1)


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory):
    d = tmp_path_factory.mktemp("pretrain_identity")
    (d / "a").mkdir(), (d / "b").mkdir()
    a = make_toy_split(d / "a" / "toy.h5", n=4, seed=5, events_per_sample=100)
    b = make_toy_split(d / "b" / "toy.h5", n=4, seed=6, events_per_sample=100)   # same name, other samples
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cache = C.build_cache(a, d / "a.h5", C.CacheParams(n_superpixels=8), teachers=toy_teachers(), progress=False)
        data = DD.load_distill_data(a, cache, progress=False)
        path = pretrain("openess", "frame2voxel", data, steps=2, ckpt_dir=d / "ckpt", progress=False,
                        log=lambda *_: None, inputs={"train_split": C.split_fingerprint(a)}, **ARCH)
    return {"path": path, "a": a, "b": b, "dir": d}


def test_a_finished_pretraining_of_the_same_split_is_reused_without_data(pretrained):
    again = pretrain("openess", "frame2voxel", None, steps=2, ckpt_dir=pretrained["dir"] / "ckpt", progress=False,
                     log=lambda *_: None, inputs={"train_split": C.split_fingerprint(pretrained["a"])}, **ARCH)
    assert again == pretrained["path"]


def test_a_finished_pretraining_of_another_split_is_refused(pretrained):
    before = pretrained["path"].read_bytes()
    with pytest.raises(ValueError, match=r"belongs to another run \(train_split: .*toy\.h5"):
        pretrain("openess", "frame2voxel", None, steps=2, ckpt_dir=pretrained["dir"] / "ckpt", progress=False,
                 log=lambda *_: None, inputs={"train_split": C.split_fingerprint(pretrained["b"])}, **ARCH)
    assert pretrained["path"].read_bytes() == before          # the checkpoint is neither moved nor rewritten
