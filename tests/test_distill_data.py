"""Streaming data: the split and its teacher cache read batch by batch through a
DataLoader give the same batches, the same training and the same evaluation as the in-memory data."""
import pytest
import torch

from openess_lite import cache as C
from openess_lite import distill_data as DD
from openess_lite import distributed as DIST
from openess_lite import evaluate as EV
from openess_lite import train as T
from openess_lite import train_config as TC

from toy_data import H, W, make_toy_split, toy_teachers


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    split = make_toy_split(d / "toy.h5")
    cache = C.build_cache(split, d / "cache.h5", C.CacheParams(n_superpixels=8), teachers=toy_teachers(H, W),
                          progress=False)
    # a cache of a subset, in another order: the streamed rows must follow the cache's indices
    subset = C.build_cache(split, d / "cache_subset.h5", C.CacheParams(n_superpixels=8),
                           teachers=toy_teachers(H, W), indices=[5, 1, 6, 2, 0], progress=False)
    return split, cache, subset


def small(**kw):
    base = dict(steps=4, batch_size=3, warmup_steps=1, feat_dim=8, f2e_dim=8, network_kwargs={"base": 4, "levels": 2})
    base.update(kw)
    return TC.TrainConfig(**base)


@pytest.mark.parametrize("setting", ["frame2voxel", "frame2spike"])
@pytest.mark.parametrize("which", ["cache", "subset"])
def test_streamed_batches_equal_in_memory_batches(files, setting, which):
    split, cache, subset = files
    path = cache if which == "cache" else subset
    memory = DD.load_distill_data(split, path, setting, progress=False)
    stream = DD.StreamingDistillData(split, path, setting)
    assert len(stream) == len(memory) and stream.in_channels == memory.in_channels
    assert stream.frame_dim == memory.frame_dim and stream.class_names == memory.class_names
    assert torch.equal(stream.sequence, memory.sequence)
    for step in range(3):
        a, b = T.make_batch(memory, small(), step), T.make_batch(stream, small(), step)
        assert a.keys() == b.keys()
        for k in a:
            assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), (step, k)


@pytest.mark.filterwarnings("ignore:This DataLoader will create")
def test_streamed_training_and_evaluation_are_bit_identical(files):
    split, cache, _ = files
    memory = DD.load_distill_data(split, cache, "frame2voxel", progress=False)
    stream = DD.StreamingDistillData(split, cache, "frame2voxel")
    cfg = small(steps=5)
    a, b = T.train(cfg, memory, progress=False), T.train(cfg, stream, progress=False, workers=2)
    assert a.history == b.history
    for (k, v), w in zip(a.model.state_dict().items(), b.model.state_dict().values()):
        assert torch.equal(v, w), k
    ma, mb = EV.evaluate_model(a.model, memory, cfg), EV.evaluate_model(b.model, stream, cfg, workers=1)
    assert ma["miou"] == mb["miou"] and ma["acc"] == mb["acc"]


def test_streaming_checks_the_cache_belongs_to_the_split(files, tmp_path):
    split, cache, _ = files
    other = make_toy_split(tmp_path / "other.h5", n=3, seed=4)
    with pytest.raises(ValueError, match="was made for"):
        DD.StreamingDistillData(other, cache)
    with pytest.raises(ValueError, match="not a complete teacher cache"):
        DD.StreamingDistillData(split, tmp_path / "missing.h5")


def test_devices_and_amp_options():
    assert DIST.resolve_device("cpu") == torch.device("cpu")
    assert DIST.resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="unknown device"):
        DIST.resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA"):
            DIST.resolve_device("cuda")


def test_amp_needs_cuda(files):
    split, cache, _ = files
    with pytest.raises(ValueError, match="needs a CUDA device"):
        T.train(small(), DD.StreamingDistillData(split, cache), device="cpu", amp=True, progress=False)
