"""The annotation-efficient study takes ``openess reproduce``'s real-data options: ``--teacher-dir``
(the tiny random stand-ins of the two real backbones from ``tests/test_frozen_teachers_real.py``) and
``--e2vid-checkpoint`` (the tiny random E2VID of ``tests/tiny_e2vid.py``, checked against
the network called by hand). A default study keeps the bundled study's identity, so its cells stay valid."""
import argparse
import json
import warnings
from dataclasses import fields
from pathlib import Path

import pytest
import torch

import openess_lite
from openess_lite import cache as C
from openess_lite import frozen_teachers as FT
from openess_lite import cli
from openess_lite.commands import efficient_study as ES
from openess_lite.commands import reproduce as R
from openess_lite.datasets.samples import SampleFile
from openess_lite.datasets.splits import resolve_splits
from openess_lite.experiments import cells as CS
from openess_lite.experiments import study as S
from openess_lite.experiments.report import BUNDLED_STUDY
from openess_lite.safe_io import file_sha256

from tiny_e2vid import e2vid, e2vid_by_hand  # noqa: F401  (fixture)
from test_frozen_teachers_real import patch_registry, teacher_dir, tiny_registry  # noqa: F401  (fixtures)

torch.set_num_threads(1)
ARCH = {"frame2voxel": dict(feat_dim=8, network_kwargs={"base": 4, "levels": 2}),
        "frame2recon": dict(feat_dim=8, network_kwargs={"widths": (4, 8, 8)})}
BUNDLED = BUNDLED_STUDY


def tiny_config(setting="frame2voxel"):
    """Table 3 of one setting, random and OpenESS, LP and one budget, one seed: 4 cells, 2 of them selection runs."""
    return S.EfficientConfig(settings=(setting,), table3_settings=(setting,), seeds=(0,), pretrain_steps=2,
                             epoch_scale=0.01, lr_grid=(1e-3,), eval_every=1, patience=1, probe_steps=5,
                             probe_pixels=200, budgets=(0.25,), full=False, parts=("table3",),
                             inits=("random", "openess"), train_overrides=dict(batch_size=2, **ARCH[setting]))


def run_tiny(toy_splits, out, cfg, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")             # toy data far from the paper's; stand-in warnings
        return S.run_efficient(out, str(toy_splits["train"]), test=str(toy_splits["test"]), config=cfg,
                               progress=False, log=lambda *a: None, cache_dir=out.parent / "caches", **kw)


def parse(args):
    parser = argparse.ArgumentParser()
    ES.configure_parser(parser)
    return parser.parse_args(args)


# --- the default study is the bundled one --------------------------------------------------------


def test_default_identity_is_the_bundled_studys():
    """The identity the default study computes today (bundled teachers, no E2VID) is the one its cells
    were stored under: the bundled file, and any resumable OUT/cells/ of a default run, stays valid."""
    bundled = json.loads(BUNDLED.read_text())
    config = bundled["config"]["table3"]
    names = {f.name for f in fields(S.EfficientConfig)}
    cfg = S.EfficientConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in config.items() if k in names})
    train_path, _, class_set = resolve_splits("synthetic", None)
    _, params, teacher_ids = S.study_teachers(train_path, class_set)
    assert teacher_ids == config["teachers"] and "teacher_dir" not in teacher_ids
    assert params == C.CacheParams(dataset=class_set)             # the bundled teachers bring no readout
    assert S._identity(cfg, teacher_ids, "synthetic") == config["identity"]
    assert S._identity(cfg, teacher_ids, "synthetic", None) == config["identity"]
    assert {c["identity"] for c in bundled["cells"]} == {config["identity"]}
    keys = {CS.cell_key(*c) for c in S.study_cells(cfg)}
    assert {c["key"] for c in bundled["cells"]} <= keys


# --- --teacher-dir --------------------------------------------------------------------------------


def test_a_study_with_a_teacher_dir_distils_the_real_teachers_under_its_own_names(tiny_registry, toy_splits,
                                                                                    tmp_path):
    out, files = tmp_path / "results", tiny_registry["files"]
    cfg = tiny_config()
    r = run_tiny(toy_splits, out, cfg, teacher_dir=tiny_registry["dir"])
    config = r["config"]["table3"]
    # the config records each role's file by name and hash, and no path of this machine
    for role, path in files.items():
        spec = FT.REAL_TEACHERS[role]
        entry = config["teacher_dir"][role]
        assert (entry["kind"], entry["file"], entry["sha256"]) == ("real", path.name, file_sha256(path))
        assert (entry["model"], entry["tag"], entry["readout"]) == (spec.model, spec.tag, spec.readout)
    assert config["teachers"]["teacher_dir"] == config["teacher_dir"]
    assert str(tmp_path) not in json.dumps(r["config"])
    # the params carry the backbones' own readouts
    assert (config["teachers"]["cache_params"]["maskclip_readout"],
            config["teachers"]["cache_params"]["dense_readout"]) == ("maskclip-resized", "convnext-head-resized")
    # the teacher cache is the real teachers' (its own file, its provenance the files' hashes)
    caches = sorted((tmp_path / "caches").glob("*.h5"))
    assert len(caches) == 1 and "-real-" in caches[0].name
    prov = C.read_provenance(caches[0])
    assert {role: prov["teachers"][role]["sha256"] for role in files} == {r_: file_sha256(p) for r_, p in files.items()}
    # the bundled teachers' study of the same config has another identity: none of these cells is its
    train_path, _, class_set = resolve_splits(str(toy_splits["train"]), str(toy_splits["test"]))
    _, _, bundled_ids = S.study_teachers(train_path, class_set)
    bundled_identity = S._identity(cfg, bundled_ids, str(toy_splits["train"]))
    assert config["identity"] != bundled_identity
    bundled_store = CS.CellStore(out / "cells", bundled_identity)
    assert all(bundled_store.get(c["key"]) is None for c in r["cells"])
    # and its pre-training checkpoints are named after the real teachers
    ckpts = list((out / "checkpoints").glob("*.pt"))
    assert ckpts and all("_real-" in p.name for p in ckpts)


def test_a_teacher_dir_that_is_not_there_is_refused_before_any_work(toy_splits, tmp_path):
    out = tmp_path / "results"
    with pytest.raises(FileNotFoundError, match="not a folder"):
        run_tiny(toy_splits, out, tiny_config(), teacher_dir=tmp_path / "absent")
    with pytest.raises(FileNotFoundError, match="ViT-B-16.openai.safetensors"):
        run_tiny(toy_splits, out, tiny_config(), teacher_dir=tmp_path)          # a folder without the files
    assert not out.exists()


# --- --e2vid-checkpoint -----------------------------------------------------------------------------


def test_the_frame2recon_cells_read_e2vids_reconstructions(e2vid, toy_splits, tmp_path, monkeypatch):
    encoded = []                                   # (split file, sample ids, inputs) of every encoding the study made

    def recording(real):
        def wrapper(path, setting, **kw):
            data = real(path, setting, **kw)
            ids = kw.get("indices")
            encoded.append((Path(path), list(range(len(data))) if ids is None else [int(i) for i in ids],
                            setting, data.inputs))
            return data
        return wrapper

    monkeypatch.setattr(S, "labelled_data", recording(S.labelled_data))
    out, cfg = tmp_path / "results", tiny_config("frame2recon")
    r = run_tiny(toy_splits, out, cfg, e2vid_checkpoint=e2vid["path"])
    assert {(p.name, s) for p, _, s, _ in encoded} == {("train.h5", "frame2recon"), ("test.h5", "frame2recon")}
    for path, ids, _, inputs in encoded:           # every sample, train and test: E2VID called by hand
        with SampleFile(path) as sf:
            expected = torch.stack([e2vid_by_hand(e2vid["model"], sf.events(i), sf.height, sf.width) for i in ids])
        torch.testing.assert_close(inputs, expected, atol=1e-5, rtol=1e-5)
    config = r["config"]["table3"]
    assert config["reconstruction"] == {"network": "E2VID", "file": e2vid["path"].name,
                                        "sha256": file_sha256(e2vid["path"]), "config": dict(e2vid["model"].config)}
    assert str(tmp_path) not in json.dumps(r["config"])
    # the identity is the ReconNet study's plus E2VID's file: a ReconNet study never takes these cells
    recon_identity = S._identity(cfg, config["teachers"], str(toy_splits["train"]))
    assert config["identity"] != recon_identity
    assert config["identity"] == S._identity(cfg, config["teachers"], str(toy_splits["train"]),
                                             config["reconstruction"])
    ckpts = list((out / "checkpoints").glob("*.pt"))
    assert ckpts and all(f"_e2vid-{file_sha256(e2vid['path'])[:8]}" in p.name for p in ckpts)


def test_e2vid_reaches_only_the_frame2recon_cells(e2vid, toy_splits, tmp_path):
    """frame2voxel inputs are unchanged in a study that also has frame2recon (the encoding kwargs per setting)."""
    study = S._Study(tiny_config(), toy_splits["train"], toy_splits["test"], None, C.CacheParams(), {}, tmp_path,
                     None, "", False, print, e2vid_checkpoint=str(e2vid["path"]), e2vid_sha256="ab" * 32)
    assert study.encode_kw("frame2recon") == {"e2vid_checkpoint": str(e2vid["path"])}
    assert study.encode_kw("frame2voxel") == {} and study.encode_kw("frame2spike") == {}
    assert study.checkpoint_variant("frame2voxel") == ""
    assert study.checkpoint_variant("frame2recon") == "_e2vid-abababab"


def test_an_e2vid_checkpoint_needs_a_frame2recon_cell_and_an_e2vid_file(e2vid, toy_splits, tmp_path):
    out = tmp_path / "results"
    with pytest.raises(ValueError, match="runs no frame2recon cell"):
        run_tiny(toy_splits, out, tiny_config("frame2voxel"), e2vid_checkpoint=e2vid["path"])
    with pytest.raises(ValueError, match="runs no frame2recon cell"):          # --quick studies voxels only
        ES.main(parse(["--quick", "--data", str(toy_splits["train"]), "--out", str(out),
                      "--e2vid-checkpoint", str(e2vid["path"])]))
    with pytest.raises(FileNotFoundError, match="rpg_e2vid"):
        run_tiny(toy_splits, out, tiny_config("frame2recon"), e2vid_checkpoint=tmp_path / "absent.pth.tar")
    assert not out.exists()


# --- the command lines hand both options to the study -------------------------------------------------


def test_reproduce_and_the_study_command_hand_both_options_to_the_study(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(R, "run_efficient", lambda out, data, **kw: calls.append(kw))
    monkeypatch.setattr(ES, "run_efficient", lambda out, data, **kw: calls.append(kw))
    options = ["--teacher-dir", str(tmp_path / "teachers"), "--e2vid-checkpoint", str(tmp_path / "e2vid.pth.tar")]
    assert cli.main(["reproduce", "--protocol", "efficient", "--out", str(tmp_path), *options]) == 0
    assert ES.main(parse(["--out", str(tmp_path), *options])) == 0
    assert len(calls) == 2
    for kw in calls:
        assert (kw["teacher_dir"], kw["e2vid_checkpoint"]) == (str(tmp_path / "teachers"),
                                                               str(tmp_path / "e2vid.pth.tar"))
