"""clip.load from the three sources: a local file, an open_clip tag (download step replaced), a bundled teacher.

No test touches the network: the only open_clip function replaced is its download step
(``open_clip.factory.download_pretrained``), by one that returns a local file or fails as offline.
"""
import importlib
import urllib.error

import open_clip
import pytest
import torch

from openess_lite import clip
L = importlib.import_module("openess_lite.clip.load")  # the module (clip.load is the function)
from openess_lite.clip import teacher as CT
from openess_lite.clip.teacher import BUNDLED_TEACHERS, build_teacher


def _save_fp16(model, path):
    torch.save({"state_dict": {k: v.half() if v.is_floating_point() else v
                               for k, v in model.state_dict().items()}}, path)
    return path


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    model, _ = build_teacher("openess-synthetic-dense", seed=3)
    return model, _save_fp16(model, tmp_path_factory.mktemp("ck") / "tiny.pt")


def test_local_checkpoint_path(tiny_ckpt):
    ref, path = tiny_ckpt
    model, preprocess, tok = clip.load("openess-synthetic-dense", pretrained=path)
    assert torch.allclose(model.visual.proj, ref.visual.proj.half().float())
    assert not model.training
    context = CT.teacher_config("openess-synthetic-dense")["text_cfg"]["context_length"]
    assert tok(["a photo of a car."]).shape == (1, context)
    assert callable(preprocess)


def test_bundled_teacher_from_data_dir(tiny_ckpt, tmp_path, monkeypatch):
    ref, path = tiny_ckpt
    monkeypatch.setattr(L, "DATA_DIR", tmp_path)
    (tmp_path / BUNDLED_TEACHERS["openess-synthetic-dense"]["file"]).write_bytes(path.read_bytes())
    model, _, _ = clip.load("openess-synthetic-dense")
    assert torch.allclose(model.logit_scale, ref.logit_scale.half().float())


def test_missing_bundled_weights_say_where_and_how(tmp_path, monkeypatch):
    monkeypatch.setattr(L, "DATA_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="train-teacher") as e:
        clip.load("openess-synthetic-vit")
    assert str(tmp_path / "teacher_vit.pt") in str(e.value)


@pytest.mark.parametrize("name", sorted(BUNDLED_TEACHERS))
def test_shipped_teachers_load(name):
    if not L.bundled_weight_path(name).is_file():
        pytest.skip(f"{name} weights not bundled in this checkout")
    model, _, tok = clip.load(name)
    with torch.no_grad():
        e = model.encode_text(tok(["a photo of a car."]), normalize=True)
    assert e.shape == (1, 128) and torch.isfinite(e).all()


@pytest.fixture(scope="module")
def rn50_file(tmp_path_factory):
    torch.manual_seed(0)
    model = open_clip.create_model("RN50")
    return model, _save_fp16(model, tmp_path_factory.mktemp("rn50") / "RN50-openai.pt")


def test_open_clip_tag_uses_the_download_step(rn50_file, monkeypatch):
    ref, path = rn50_file
    asked = []

    def fake_download(cfg, *args, **kwargs):  # what open_clip would fetch (or find in its cache)
        asked.append(cfg)
        return str(path)

    monkeypatch.setattr(open_clip.factory, "download_pretrained", fake_download)
    model, _, tok = clip.load("RN50", pretrained="openai")
    assert len(asked) == 1
    assert torch.allclose(model.visual.attnpool.c_proj.weight, ref.visual.attnpool.c_proj.weight.half().float())
    assert clip.dense_features(model, torch.rand(1, 3, 64, 64)).shape == (1, 1024, 2, 2)


def test_offline_tag_error_says_how_to_get_it(monkeypatch):
    def offline(cfg, *args, **kwargs):
        raise urllib.error.URLError("no network")

    monkeypatch.setattr(open_clip.factory, "download_pretrained", offline)
    with pytest.raises(RuntimeError, match="online|internet") as e:
        clip.load("RN50", pretrained="openai")
    msg = str(e.value)
    assert "RN50" in msg and "openai" in msg and "~/.cache" in msg


def test_bad_names_and_paths(tmp_path):
    with pytest.raises(ValueError, match="unknown model"):
        clip.load("no-such-clip")
    with pytest.raises(ValueError, match="name"):
        clip.load("")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        clip.load("openess-synthetic-vit", pretrained=tmp_path / "missing.pt")
