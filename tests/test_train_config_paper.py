"""``--preset paper``: the paper's settings from the split's class set, and 2 steps of
it on fixture files (DDD17's 352x200, the preset's network, optimiser and losses; batch 2 instead of 8
to keep a CPU test short), streamed through the DataLoader."""
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from openess_lite import distill_data as DD
from openess_lite import evaluate as EV
from openess_lite import events as E
from openess_lite import train as T
from openess_lite import train_config as TC
from openess_lite.datasets.samples import SampleWriter
from openess_lite.superpixels import SUPERPIXEL_PRESETS

from bench_modules import load_bench_module

ROOT = Path(__file__).resolve().parents[1]


def blank_split(path, height, width, class_set, n=3):
    with SampleWriter(path, height=height, width=width, dataset=class_set[:4], class_set=class_set) as w:
        for _ in range(n):
            w.add(E.empty(0), np.zeros((height, width, 3), np.uint8), np.zeros((height, width), np.uint8), 10)
    return path


def test_paper_config_follows_the_dataset(tmp_path):
    dsec = blank_split(tmp_path / "dsec.h5", 440, 640, "dsec11", n=20)
    cfg = TC.paper_config(dsec)
    assert (cfg.batch_size, cfg.lr, cfg.setting, cfg.method) == (8, 5e-4, "frame2voxel", "openess")
    assert cfg.steps == math.ceil(30 * 20 / 8)                      # 30 epochs of the split
    assert cfg.network_kwargs == {"base": 32, "levels": 3, "num_residual": 2}   # E2VID: 32-64-128-256
    assert cfg.warmup_steps == 0 and cfg.min_lr_ratio == 0.0            # cosine from lr to 0
    assert T.schedule_factor(cfg.steps // 2, cfg) == pytest.approx(0.5 * (1 + math.cos(math.pi * (cfg.steps // 2) / cfg.steps)))
    assert TC.paper_superpixels(dsec) == SUPERPIXEL_PRESETS["dsec"] == 100
    assert TC.paper_config(dsec, batch_size=4).steps == math.ceil(30 * 20 / 4)
    ddd = blank_split(tmp_path / "ddd.h5", 200, 352, "ddd17")
    assert TC.paper_superpixels(ddd) == SUPERPIXEL_PRESETS["ddd17"] == 25
    with pytest.warns(UserWarning, match="the paper trains dsec at 640x440"):
        TC.paper_config(blank_split(tmp_path / "small.h5", 110, 160, "dsec11"))
    with pytest.raises(ValueError, match="neither"):
        TC.paper_config(blank_split(tmp_path / "syn.h5", 16, 16, "synthetic"))


def test_two_steps_of_the_paper_preset_on_fixture_files(tmp_path):
    fx = load_bench_module("paper_fixture")
    split = fx.write_samples(tmp_path / "ddd17.h5", 4, "ddd17", distinct=2)
    cache = fx.write_cache(split, tmp_path / "ddd17.cache.h5", n_superpixels=TC.paper_superpixels(split))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the fixture has the preset's size and window: no warning
        cfg = TC.paper_config(split, steps=2, batch_size=2)
    data = DD.StreamingDistillData(split, cache, cfg.setting)
    r = T.train(cfg, data, progress=False)
    assert len(r.history) == 2 and all(math.isfinite(h["loss"]) and h["f2e"] > 0 and h["t2e"] > 0 for h in r.history)
    assert r.history[0]["lr"] == pytest.approx(5e-4)
    m = EV.evaluate_model(r.model, data, cfg)
    assert len(m["iou"]) == 6 and 0 <= m["miou_official"] <= m["miou"] + 1e-9
