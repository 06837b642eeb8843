"""Reconstruction tests: the leaky integrator's closed form, E2VID checkpoints, ReconNet I/O."""
import math

import numpy as np
import pytest
import torch

from openess_lite import events as E
from openess_lite.encodings import recon as R
from openess_lite.models import e2vid as E2V
from openess_lite.models import recon_net as RN
from openess_lite.recipes import recon_net as RR


def random_events(n, height=10, width=14, seed=0):
    rng = np.random.default_rng(seed)
    return E.make_events(rng.integers(0, width, n), rng.integers(0, height, n),
                         np.sort(rng.integers(0, 100_000, n)), rng.choice([-1, 1], n))


@pytest.mark.parametrize("cutoff_hz", [0.0, 5.0, 50.0])
def test_leaky_integration_closed_form_matches_stepping(cutoff_hz):
    ev = random_events(600)
    got = R.leaky_integration(ev, 10, 14, contrast=0.3, cutoff_hz=cutoff_hz, t_end_us=120_000)
    want = R.leaky_integration_reference(ev, 10, 14, contrast=0.3, cutoff_hz=cutoff_hz, t_end_us=120_000)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_leaky_integration_reference_by_hand():
    # +C at t = 0, then -C at t = T (T = one time constant 1 / alpha): read at 2T, C (e^-2 - e^-1)
    T = round(1e6 / (2 * math.pi * 5.0))
    ev = E.make_events([0, 0], [0, 0], [0, T], [1, -1])
    got = R.leaky_integration_reference(ev, 1, 1, contrast=0.2, cutoff_hz=5.0, t_end_us=2 * T)
    alpha_t = 2 * math.pi * 5.0 * 1e-6 * T
    assert got[0, 0] == pytest.approx(0.2 * (math.exp(-2 * alpha_t) - math.exp(-alpha_t)), rel=1e-12)


def test_leaky_integration_without_leak_counts_steps():
    ev = E.make_events([1, 1, 1, 2], [0, 0, 0, 0], [0, 10, 20, 30], [1, 1, -1, -1])
    got = R.leaky_integration(ev, 1, 3, contrast=0.25, cutoff_hz=0.0)
    np.testing.assert_allclose(got[0], [0.0, 0.25, -0.25])


def test_leaky_integration_recovers_a_step_edge():
    # A pixel that brightened by 3 thresholds reads +3C; its unchanged neighbour reads 0.
    ev = E.make_events([4, 4, 4], [2, 2, 2], [100, 200, 300], [1, 1, 1])
    got = R.leaky_integration(ev, 5, 8, contrast=0.2, cutoff_hz=0.0)
    assert got[2, 4] == pytest.approx(0.6) and np.count_nonzero(got) == 1


def test_leaky_integration_bad_inputs():
    ev = random_events(20)
    with pytest.raises(ValueError, match="contrast must be positive"):
        R.leaky_integration(ev, 10, 14, contrast=0)
    with pytest.raises(ValueError, match="cutoff_hz must be >= 0"):
        R.leaky_integration(ev, 10, 14, cutoff_hz=-1)
    with pytest.raises(ValueError, match="before the last event"):
        R.leaky_integration(ev, 10, 14, t_end_us=0)
    assert R.leaky_integration(E.empty(0), 3, 4).shape == (3, 4)


def test_fit_gain_offset_and_metrics():
    rng = np.random.default_rng(0)
    truth = rng.uniform(0.2, 0.8, (32, 32))
    fitted = R.fit_gain_offset(3 * truth - 1, truth)            # an affine copy is recovered exactly
    np.testing.assert_allclose(fitted, truth, atol=1e-6)
    m = R.reconstruction_metrics(fitted, truth)
    assert m["mse"] < 1e-10 and m["ssim"] > 0.999
    worse = R.reconstruction_metrics(np.full_like(truth, truth.mean()), truth)
    assert worse["mse"] == pytest.approx(truth.var()) and worse["ssim"] < 0.1
    with pytest.raises(ValueError, match="one shape"):
        R.reconstruction_metrics(truth, truth[:10])


# ----------------------------------------------------------------------------- E2VID


def small_e2vid(**cfg):
    torch.manual_seed(0)
    return E2V.E2VIDRecurrent({"num_bins": 5, "num_encoders": 2, "base_num_channels": 8, **cfg})


def test_e2vid_default_architecture_matches_the_paper_sizes():
    m = E2V.E2VIDRecurrent({"num_bins": 5})
    names = m.state_dict().keys()
    assert "unetrecurrent.head.conv2d.weight" in names
    assert "unetrecurrent.encoders.2.recurrent_block.Gates.weight" in names
    assert m.unetrecurrent.encoders[2].recurrent_block.Gates.out_channels == 4 * 256   # 32->64->128->256
    assert m.unetrecurrent.head.conv2d.kernel_size == (5, 5)


@pytest.mark.parametrize("cfg", [{}, {"norm": "BN", "use_upsample_conv": False}])
def test_e2vid_checkpoint_roundtrip(tmp_path, cfg):
    model = small_e2vid(**cfg).eval()
    path = E2V.save_e2vid_checkpoint(model, tmp_path / "e2vid.pth.tar")
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"arch", "model", "state_dict"}
    loaded = E2V.load_e2vid(path)
    x = torch.randn(1, 5, 16, 24)
    a, states = model(x, None)
    b, _ = loaded(x, None)
    assert torch.allclose(a, b) and a.shape == (1, 1, 16, 24)
    assert ((a >= 0) & (a <= 1)).all() and len(states) == 2


def test_e2vid_reconstructor_pads_and_keeps_state():
    rec = E2V.E2VIDReconstructor(small_e2vid())
    v = torch.randn(5, 13, 21)
    img1 = rec(v)
    img2 = rec(v)                                   # the ConvLSTM state has moved on
    assert img1.shape == (13, 21) and not torch.allclose(img1, img2)
    rec.reset()
    assert torch.allclose(rec(v), img1)
    with pytest.raises(ValueError, match="expected a voxel grid"):
        rec(torch.randn(3, 13, 21))


def test_e2vid_legacy_serialisation_loads(tmp_path):
    # The released E2VID file predates torch's zip format; weights_only loading must still read it.
    model = small_e2vid().eval()
    raw = {"arch": "E2VIDRecurrent", "model": dict(model.config), "state_dict": model.state_dict()}
    torch.save(raw, tmp_path / "old.pth.tar", _use_new_zipfile_serialization=False)
    x = torch.randn(1, 5, 8, 8)
    assert torch.allclose(E2V.load_e2vid(tmp_path / "old.pth.tar")(x)[0], model(x)[0])


def test_e2vid_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="rpg_e2vid"):
        E2V.load_e2vid(tmp_path / "nope.pth.tar")


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.pop("state_dict"), r"missing key\(s\) \['state_dict'\]"),
    (lambda d: d.pop("arch"), r"missing key\(s\) \['arch'\]"),
    (lambda d: d.update(arch="FireNet"), "arch 'FireNet' is not supported"),
    (lambda d: d.update(model={"num_encoders": 2}), "name 'num_bins'"),
    (lambda d: d["state_dict"].pop("unetrecurrent.head.conv2d.weight"), "missing \\['unetrecurrent.head.conv2d.weight'\\]"),
    (lambda d: d["model"].update(num_encoders=3), "does not fit the architecture"),
])
def test_e2vid_broken_checkpoints(tmp_path, mutate, match):
    model = small_e2vid()
    raw = {"arch": "E2VIDRecurrent", "model": dict(model.config), "state_dict": dict(model.state_dict())}
    mutate(raw)
    torch.save(raw, tmp_path / "bad.pth.tar")
    with pytest.raises(ValueError, match=match):
        E2V.load_e2vid(tmp_path / "bad.pth.tar")


def test_e2vid_not_a_dict(tmp_path):
    torch.save([1, 2, 3], tmp_path / "list.pt")
    with pytest.raises(ValueError, match="expected the E2VID checkpoint dict"):
        E2V.load_e2vid(tmp_path / "list.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="could not read"):
        E2V.load_e2vid(tmp_path / "junk.pt")


# ----------------------------------------------------------------------------- ReconNet


def test_recon_input_and_net_shapes():
    ev = random_events(500, 16, 24)
    x = R.recon_input(ev, 16, 24, num_steps=3)
    assert x.shape == (3, 5, 16, 24)
    assert float(x.sum()) == pytest.approx(0.5 * int(ev["p"].astype(int).sum()), abs=1e-3)  # every event counted once
    net = RN.ReconNet()
    out = net(x[None])
    assert out.shape == (1, 1, 16, 24) and ((out >= 0) & (out <= 1)).all()
    assert net(R.recon_input(E.empty(0), 15, 23)[None]).shape == (1, 1, 15, 23)     # odd sizes work
    with pytest.raises(ValueError, match="expected voxels"):
        net(x)


def test_recon_net_save_load_roundtrip_fp16(tmp_path):
    torch.manual_seed(0)
    net = RN.ReconNet(channels=8).eval()
    path = RN.save_recon_net(net, tmp_path / "rn.pt", epochs=1)
    raw = torch.load(path, weights_only=True)
    assert all(v.dtype == torch.float16 for v in raw["state_dict"].values() if v.is_floating_point())
    loaded = RN.load_recon_net(path)
    x = torch.randn(1, 2, 5, 16, 16)
    assert torch.allclose(net(x), loaded(x), atol=2e-3)
    assert loaded.meta["epochs"] == 1
    with pytest.raises(FileNotFoundError, match="openess train-recon"):
        RN.load_recon_net(tmp_path / "missing.pt")
    torch.save({"arch": "Other"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a ReconNet checkpoint"):
        RN.load_recon_net(tmp_path / "other.pt")


def _tiny_split(path, n=4, h=16, w=24, with_intensity=True):
    from openess_lite.datasets.samples import SampleWriter

    rng = np.random.default_rng(1)
    with SampleWriter(path, height=h, width=w, dataset="synthetic", class_set="dsec11") as wr:
        for i in range(n):
            ev = random_events(300, h, w, seed=i)
            extra = {"intensity": rng.uniform(0, 1, (h, w))} if with_intensity else {}
            wr.add(ev, np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.uint8), 200_000, **extra)
    return path


def test_training_runs_checkpoints_and_resumes(tmp_path):
    split = _tiny_split(tmp_path / "train.h5")
    out = tmp_path / "rn.pt"
    logs = []
    RR.train_recon_net(split, out, max_epochs=2, batch_size=2, channels=4, log=logs.append)
    assert out.exists() and (tmp_path / "rn.pt.ckpt").exists()
    RR.train_recon_net(split, out, max_epochs=3, batch_size=2, channels=4, log=logs.append)
    assert any("resumed" in line and "epoch 2" in line for line in logs)
    assert RN.load_recon_net(out).meta["epochs"] == 3
    scores = RN.evaluate_reconstructions(split, model=RN.load_recon_net(out))
    assert set(scores) == {"leaky", "mean_frame", "reconnet", "reconnet_fitted"} and scores["reconnet"]["n"] == 4


def test_a_truncated_checkpoint_is_set_aside_and_training_starts_afresh(tmp_path):
    split = _tiny_split(tmp_path / "train.h5")
    out, ckpt = tmp_path / "rn.pt", tmp_path / "rn.pt.ckpt"
    RR.train_recon_net(split, out, max_epochs=1, batch_size=2, channels=4, log=lambda s: None)
    cut = ckpt.read_bytes()[: ckpt.stat().st_size // 2]     # a copy that ran out of disk
    ckpt.write_bytes(cut)
    logs = []
    with pytest.warns(UserWarning, match=r"ReconNet training checkpoint .*rn\.pt\.ckpt is truncated or corrupt.*"
                                         r"Set aside as .*rn\.pt\.ckpt\.corrupt"):
        RR.train_recon_net(split, out, max_epochs=2, batch_size=2, channels=4, log=logs.append)
    assert (tmp_path / "rn.pt.ckpt.corrupt").read_bytes() == cut and not any("resumed" in s for s in logs)
    assert sum(line.startswith("epoch ") for line in logs) == 2 and RN.load_recon_net(out).meta["epochs"] == 2
    assert not list(tmp_path.glob("*.partial"))                                   # the checkpoint is written whole


def test_training_needs_intensity(tmp_path):
    split = _tiny_split(tmp_path / "real.h5", with_intensity=False)
    with pytest.raises(ValueError, match="no 'intensity' field"):
        RR.train_recon_net(split, tmp_path / "rn.pt", max_epochs=1)


def test_train_recon_command(tmp_path, capsys):
    from openess_lite import cli

    split = _tiny_split(tmp_path / "train.h5")
    out = tmp_path / "cmd.pt"
    rc = cli.main(["train-recon", "--train", str(split), "--test", str(split), "--out", str(out),
                   "--epochs", "1", "--batch-size", "2", "--checkpoint", str(tmp_path / "c.ckpt")])
    assert rc == 0 and out.exists() and (tmp_path / "c.ckpt").exists()
    printed = capsys.readouterr().out
    assert "reconnet" in printed and "SSIM" in printed


def test_recon_net_parameter_count_as_its_docstring_says():
    assert sum(p.numel() for p in RN.ReconNet().parameters()) == 77_025
