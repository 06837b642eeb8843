"""frame2recon from E2VID's reconstructions when an E2VID checkpoint is given:
``openess train --preset paper --setting frame2recon --e2vid-checkpoint PATH`` and
``openess reproduce --setting frame2recon --e2vid-checkpoint PATH``.

No E2VID weights are bundled or downloadable here, so a small randomly initialised E2VID is saved in
the official checkpoint format; the reconstruction the encoder gives is checked against the network
called directly on voxel grids cut by hand (rpg_e2vid's 0.35 events per pixel per grid, oldest grid
first, state carried between grids, reset per window).
"""
import json
import math
import warnings

import numpy as np
import pytest
import torch

from openess_lite import cli
from openess_lite import distill_data as DD
from openess_lite import events as E
from openess_lite import train_config as TC
from openess_lite.datasets.samples import SampleFile
from openess_lite.models import e2vid as E2V
from openess_lite.safe_io import file_sha256

from bench_modules import load_bench_module
from toy_data import reproduce_on_toy_splits
from tiny_e2vid import e2vid, e2vid_by_hand  # noqa: F401  (fixture)

torch.set_num_threads(1)


def random_window(n, height, width, seed=0):
    rng = np.random.default_rng(seed)
    return E.make_events(rng.integers(0, width, n), rng.integers(0, height, n), np.sort(rng.integers(0, 50_000, n)),
                         rng.choice([-1, 1], n))


def test_frame2recon_input_is_e2vids_reconstruction(e2vid):
    H, W = 40, 56                                          # 784 events per grid: 2000 events are 3 grids
    ev = random_window(2000, H, W)
    encoder = DD.SampleEncoder("frame2recon", H, W, e2vid_checkpoint=e2vid["path"])
    got = encoder(ev, 0)
    assert got.shape == (1, H, W) and 0 <= float(got.min()) and float(got.max()) <= 1
    torch.testing.assert_close(got, e2vid_by_hand(e2vid["model"], ev, H, W), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(encoder(ev, 1), got)         # the state starts afresh for every window
    # not the kit's ReconNet, and the state carried over the earlier grids matters
    assert not torch.allclose(DD.SampleEncoder("frame2recon", H, W)(ev, 0), got, atol=1e-3)
    assert not torch.allclose(e2vid_by_hand(e2vid["model"], ev[-784:], H, W), got, atol=1e-4)
    record = encoder.reconstruction
    assert record == {"network": "E2VID", "file": "E2VID_tiny.pth.tar", "sha256": file_sha256(e2vid["path"]),
                      "config": dict(e2vid["model"].config)}
    assert DD.SampleEncoder("frame2recon", H, W).reconstruction["network"] != "E2VID"


def test_an_e2vid_checkpoint_needs_frame2recon(e2vid, tmp_path):
    with pytest.raises(ValueError, match="frame2recon"):
        DD.SampleEncoder("frame2voxel", 8, 8, e2vid_checkpoint=e2vid["path"])
    with pytest.raises(FileNotFoundError, match="rpg_e2vid"):
        DD.SampleEncoder("frame2recon", 8, 8, e2vid_checkpoint=tmp_path / "absent.pth.tar")


def test_two_paper_preset_steps_on_e2vid_reconstructions(e2vid, tmp_path):
    fx = load_bench_module("paper_fixture")
    split = fx.write_samples(tmp_path / "ddd17.h5", 4, "ddd17", distinct=2)     # 352 x 200, 32,000 events
    cache = fx.write_cache(split, tmp_path / "ddd17.cache.h5", n_superpixels=TC.paper_superpixels(split))
    cfg = TC.paper_config(split, steps=2, batch_size=2, setting="frame2recon")
    assert cfg.setting == "frame2recon" and cfg.network_kwargs == {}             # the kit's recon network
    data = DD.StreamingDistillData(split, cache, "frame2recon", e2vid_checkpoint=e2vid["path"])
    with SampleFile(split) as sf:
        ev = sf.events(3)
    torch.testing.assert_close(data[3]["input"], e2vid_by_hand(e2vid["model"], ev, 200, 352), atol=1e-5, rtol=1e-5)
    out = tmp_path / "run.json"
    with warnings.catch_warnings():
        warnings.simplefilter("error")           # the fixture has the preset's size and window: no warning
        code = cli.main(["train", "--preset", "paper", "--setting", "frame2recon", "--e2vid-checkpoint",
                         str(e2vid["path"]), "--data", str(split), "--cache", str(cache), "--steps", "2",
                         "--batch-size", "2", "--out", str(out), "--no-progress", "--threads", "1"])
    assert code == 0
    record = json.loads(out.read_text())
    assert record["config"]["setting"] == "frame2recon" and record["config"]["lr"] == 5e-4
    assert record["reconstruction"]["network"] == "E2VID"
    assert record["reconstruction"]["sha256"] == file_sha256(e2vid["path"])
    assert len(record["history"]) == 2 and all(math.isfinite(h["loss"]) and h["f2e"] > 0 and h["t2e"] > 0
                                               for h in record["history"])
    with pytest.raises(ValueError, match="frame2recon"):                          # voxels read no reconstruction
        cli.main(["train", "--preset", "paper", "--e2vid-checkpoint", str(e2vid["path"]), "--data", str(split),
                  "--cache", str(cache), "--steps", "1", "--batch-size", "2", "--no-progress"])


def test_reproduce_frame2recon_with_e2vid(e2vid, toy_splits, tmp_path, monkeypatch):
    out, run = reproduce_on_toy_splits(toy_splits, tmp_path, monkeypatch,
                                       "--setting", "frame2recon", "--e2vid-checkpoint", str(e2vid["path"]))
    assert run["setting"] == "frame2recon"
    assert run["reconstruction"]["network"] == "E2VID" and run["reconstruction"]["sha256"] == file_sha256(e2vid["path"])
    names = sorted(p.name for p in (out / "checkpoints").glob("*.pt"))
    tag = f"frame2recon-e2vid-{file_sha256(e2vid['path'])[:8]}"
    assert names and all(n.startswith(tag + "_") for n in names)   # never resumed by a ReconNet run
    with pytest.raises(ValueError, match="frame2recon"):
        cli.main(["reproduce", "--data", str(toy_splits["train"]), "--e2vid-checkpoint", str(e2vid["path"]),
                  "--steps", "1", "--out", str(tmp_path / "voxel"), "--no-progress"])


def test_grid_size_is_rpg_e2vids_rule():
    rec = E2V.E2VIDReconstructor(E2V.E2VIDRecurrent({"num_bins": 5, "num_encoders": 1, "base_num_channels": 2}))
    assert E2V.EVENTS_PER_PIXEL == 0.35 and rec.events_per_grid(440, 640) == round(0.35 * 440 * 640)

