"""``--device``, ``--amp``, ``--workers`` on ``openess reproduce`` and on the efficient study.

The options are the training command's (``commands.options.add_device_args``, one definition); the default,
and ``--device cpu`` said out loud, give the same run as before the options existed; an
unavailable device fails before any work starts; the values reach every training run and every
evaluation (captured by wrapping the library's ``train`` / ``evaluate_model`` / ``linear_probe``).
"""
import argparse
import importlib
import json
import warnings

import pytest
import torch

from openess_lite import cli
from openess_lite import distributed as DIST
from openess_lite import evaluate as ev
from openess_lite import train as T
from openess_lite.commands import efficient_study as ES
from openess_lite.commands import options
from openess_lite.commands import reproduce as R
from openess_lite.commands import train as train_command
from openess_lite.experiments import annotation_free as AF
from openess_lite.experiments import study as S

FT = importlib.import_module("openess_lite.experiments.finetune")   # the package exports a function of that name

ARCH = dict(feat_dim=8, network_kwargs={"base": 4, "levels": 2})
NO_GPU = pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal on a machine without CUDA")


@pytest.fixture(autouse=True)
def own_cache_dir(tmp_path, monkeypatch):
    """Teacher caches of these runs go to a temporary folder, never the repository's cache/."""
    monkeypatch.setenv("OPENESS_CACHE_DIR", str(tmp_path / "cache"))


def _reproduce(toy_splits, out, *extra):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cli.main(["reproduce", "--data", str(toy_splits["train"]), "--test", str(toy_splits["test"]),
                         "--steps", "2", "--superpixels", "8", "--out", str(out), "--no-progress",
                         "--threads", "1", *extra])


def _parse(configure, argv):
    parser = argparse.ArgumentParser()
    configure(parser)
    return parser.parse_args(argv)


# --- the options: one definition, the same defaults --------------------------------------------


@pytest.mark.parametrize("configure", [R.configure_parser, ES.configure_parser, train_command.configure_parser])
def test_every_command_takes_the_training_commands_device_options(configure):
    required = ["--data", "x.h5"] if configure is train_command.configure_parser else []
    default = options.device_kwargs(_parse(configure, required))
    assert default == {"device": torch.device("cpu"), "amp": False, "workers": 0}
    explicit = options.device_kwargs(_parse(configure, required + ["--device", "cpu", "--workers", "2"]))
    assert explicit == {"device": torch.device("cpu"), "amp": False, "workers": 2}


def test_reproduce_device_cpu_is_the_default_run_bit_for_bit(toy_splits, tmp_path):
    default, explicit = tmp_path / "default", tmp_path / "cpu"
    assert _reproduce(toy_splits, default) == 0
    assert _reproduce(toy_splits, explicit, "--device", "cpu") == 0
    assert (json.loads((default / "summary.json").read_text())
            == json.loads((explicit / "summary.json").read_text()))
    for method in AF.RESULT_METHODS:   # the trained weights too, not only the rounded metrics
        a = T.load_checkpoint(default / "checkpoints" / f"frame2voxel_{method}_seed0.pt")
        b = T.load_checkpoint(explicit / "checkpoints" / f"frame2voxel_{method}_seed0.pt")
        assert a["config"] == b["config"] and a["history"] == b["history"]
        for name, tensor in a["model"].items():
            assert torch.equal(tensor, b["model"][name]), (method, name)
    for out in (default, explicit):
        run = json.loads((out / "run.json").read_text())
        assert run["device"] == "cpu" and run["amp"] is False


@NO_GPU
@pytest.mark.parametrize("extra, message", [(["--device", "cuda"], "sees no CUDA GPU"),
                                            (["--amp"], "amp .* needs a CUDA device")])
def test_an_unavailable_device_fails_clearly_before_any_work(toy_splits, tmp_path, extra, message):
    out = tmp_path / "results"
    with pytest.raises(ValueError, match=message):
        _reproduce(toy_splits, out, *extra)
    with pytest.raises(ValueError, match=message):    # the study's own sizes: no --steps, --superpixels
        cli.main(["reproduce", "--protocol", "efficient", "--data", str(toy_splits["train"]), "--test",
                  str(toy_splits["test"]), "--out", str(out), "--no-progress", "--threads", "1", *extra])
    with pytest.raises(ValueError, match=message):
        ES.main(_parse(ES.configure_parser, ["--data", str(toy_splits["train"]), "--out", str(out), *extra]))
    assert not out.exists()                      # refused before a cache, checkpoint or result was written


# --- the values reach every training run and evaluation ------------------------------------------


class _Recorder:
    """Wraps a library function: records the device keywords of every call, then runs the real
    function on the CPU (the recorded values are what the job asked for; this machine may have no GPU)."""

    def __init__(self, real, keys):
        self.real, self.keys, self.calls = real, keys, []

    def __call__(self, *args, **kw):
        self.calls.append({k: kw.get(k) for k in self.keys})
        return self.real(*args, **{**kw, **{k: v for k, v in (("device", "cpu"), ("amp", False), ("workers", 0))
                                           if k in self.keys}})


ASKED = {"device": torch.device("cpu", 0), "amp": True, "workers": 3}   # distinct from every default


def test_annotation_free_forwards_device_amp_workers_to_every_run(toy_splits, tmp_path, monkeypatch):
    for module in (T, DIST):                                          # the run's check and train()'s
        monkeypatch.setattr(module, "check_amp", lambda device, amp: None)   # amp=True stands for a CUDA run
    train = _Recorder(T.train, ("device", "amp", "workers"))
    evaluate = _Recorder(ev.evaluate_model, ("workers",))
    monkeypatch.setattr(T, "train", train)
    monkeypatch.setattr(ev, "evaluate_model", evaluate)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        AF.run_annotation_free(str(toy_splits["train"]), test=str(toy_splits["test"]), steps=1, n_superpixels=8,
                               out=tmp_path / "results", progress=False, log=lambda *a: None, **ASKED)
    assert train.calls == [ASKED] * len(AF.RESULT_METHODS)
    assert evaluate.calls == [{"workers": 3}] * len(AF.RESULT_METHODS)
    run = json.loads((tmp_path / "results" / "run.json").read_text())
    assert run["device"] == "cpu:0" and run["amp"] is True


def test_efficient_study_forwards_device_to_pretraining_probe_and_finetuning(toy_splits, tmp_path, monkeypatch):
    monkeypatch.setattr(S, "check_amp", lambda device, amp: None)
    train = _Recorder(FT.train, ("device", "amp", "workers"))
    evaluate = _Recorder(FT.evaluate_model, ("workers",))
    probe = _Recorder(S.linear_probe, ("device",))
    monkeypatch.setattr(FT, "train", train)
    monkeypatch.setattr(FT, "evaluate_model", evaluate)
    monkeypatch.setattr(S, "linear_probe", probe)
    cfg = S.EfficientConfig(settings=("frame2voxel",), table3_settings=("frame2voxel",), seeds=(0,),
                            pretrain_steps=1, epoch_scale=0.01, lr_grid=(1e-3,), eval_every=1, patience=1,
                            probe_steps=2, probe_pixels=50, budgets=(0.25,), full=False, parts=("table3",),
                            inits=("random", "openess"), train_overrides=dict(batch_size=2, **ARCH))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = S.run_efficient(tmp_path / "results", str(toy_splits["train"]), test=str(toy_splits["test"]),
                                 config=cfg, progress=False, log=lambda *a: None, **ASKED)
    # one pre-training (OpenESS; random has none) and the fine-tuning chunks: every one asked for the device
    assert len(train.calls) >= 3 and all(c == ASKED for c in train.calls)
    assert evaluate.calls and all(c == {"workers": 3} for c in evaluate.calls)
    assert probe.calls == [{"device": torch.device("cpu", 0)}] * 2          # LP of random and of OpenESS
    assert result["config"]["table3"]["device"] == "cpu:0" and result["config"]["table3"]["amp"] is True
    assert {c["device"] for c in result["cells"]} == {"cpu:0"}


def test_reproduce_and_the_study_command_hand_the_options_to_the_study(monkeypatch, tmp_path, toy_splits):
    calls = []
    monkeypatch.setattr(R, "run_efficient", lambda out, data, **kw: calls.append(kw))
    monkeypatch.setattr(ES, "run_efficient", lambda out, data, **kw: calls.append(kw))
    assert cli.main(["reproduce", "--protocol", "efficient", "--out", str(tmp_path), "--workers", "2"]) == 0
    assert ES.main(_parse(ES.configure_parser, ["--out", str(tmp_path), "--workers", "2"])) == 0
    for kw in calls:
        assert (kw["device"], kw["amp"], kw["workers"]) == (torch.device("cpu"), False, 2)
