"""``openess reproduce --teacher-dir`` with the paper's two real backbones.

No pretrained weight can be downloaded here, and the real ViT-B/16 (150M parameters) and
convnext_large_d_320 (350M) are too slow to build with weights in a CPU test. So the registry is
checked against the paper's backbones and against the real architectures on PyTorch's meta device, and
the wiring (file names, loading through open_clip, each role's readout, input size, provenance, cache
file) runs on tiny open_clip models of the same two kinds, random weights saved as the state-dict
files ``open_clip.create_model_and_transforms(name, pretrained=FILE)`` loads, put in place of the
real names in ``frozen_teachers.REAL_TEACHERS``. The readouts are compared with independent computations on
the same weights: MaskCLIP on the resized frame for the ViT, FC-CLIP's own way of running the head
(each location as a 1x1 input) for the ConvNeXt.
"""
import json
from dataclasses import replace

import open_clip
import pytest
import torch
import torch.nn.functional as F
from safetensors.torch import save_file

from openess_lite import cache as C
from openess_lite import frozen_teachers as FT
from openess_lite import clip
from openess_lite.clip import dense as D
from openess_lite.datasets.samples import SampleFile
from openess_lite.safe_io import file_sha256

from toy_data import reproduce_on_toy_splits

torch.set_num_threads(1)
TEXT = dict(context_length=77, vocab_size=49408, width=32, heads=2, layers=1)
TINY = {  # role -> (tiny open_clip config standing in for the real architecture, weights-file suffix)
    "maskclip": ("openess-test-tiny-vit", dict(embed_dim=48, vision_cfg=dict(
        image_size=224, layers=2, width=64, head_width=32, patch_size=16), text_cfg=TEXT), ".bin"),
    "dense_teacher": ("openess-test-tiny-convnext", dict(embed_dim=32, vision_cfg=dict(
        timm_model_name="convnext_atto", timm_model_pretrained=False, timm_pool="", timm_proj="mlp",
        image_size=320), text_cfg=TEXT), ".safetensors"),
}


@pytest.fixture(scope="module")
def teacher_dir(tmp_path_factory):
    """A teacher dir with tiny random stand-ins of both backbones, each under its role's file name."""
    d = tmp_path_factory.mktemp("teacher_dir")
    configs = tmp_path_factory.mktemp("configs")
    for name, cfg, _ in TINY.values():
        (configs / f"{name}.json").write_text(json.dumps(cfg))
    open_clip.add_model_config(configs)
    files, models = {}, {}
    with pytest.MonkeyPatch.context() as mp:
        patch_registry(mp)
        for seed, (role, (name, _, suffix)) in enumerate(TINY.items()):
            torch.manual_seed(seed)
            models[role] = open_clip.create_model(name).eval()
            files[role] = d / FT.REAL_TEACHERS[role].filename(suffix)
            if suffix == ".safetensors":
                save_file(models[role].state_dict(), str(files[role]))
            else:
                torch.save(models[role].state_dict(), files[role])
    return {"dir": d, "files": files, "models": models}


def patch_registry(mp):
    """``REAL_TEACHERS`` with the tiny architectures in place of the real names (tags and readouts kept)."""
    for role, (name, _, _) in TINY.items():
        mp.setitem(FT.REAL_TEACHERS, role, replace(FT.REAL_TEACHERS[role], model=name))


@pytest.fixture
def tiny_registry(monkeypatch, teacher_dir):
    patch_registry(monkeypatch)
    return teacher_dir


# ------------------------------------------------------------------ the registry is the paper's


def test_registry_is_the_papers_backbones_and_the_real_architectures():
    rows = {"MaskCLIP": ("ViT-B-16", "openai"), "FC-CLIP": ("convnext_large_d_320", "laion2b_s29b_b131k_ft_soup")}
    assert (FT.REAL_TEACHERS["maskclip"].model, FT.REAL_TEACHERS["maskclip"].tag) == rows["MaskCLIP"]
    assert (FT.REAL_TEACHERS["dense_teacher"].model, FT.REAL_TEACHERS["dense_teacher"].tag) == rows["FC-CLIP"]
    # each tag is one open_clip knows, and each role's readout needs the tower its backbone has
    expected = {"maskclip": ("vit", D.is_vit, 224, 16), "dense_teacher": ("convnext", D.is_timm_convnet, 320, 32)}
    for role, (tower, is_tower, size, multiple) in expected.items():
        spec = FT.REAL_TEACHERS[role]
        assert open_clip.get_pretrained_cfg(spec.model, spec.tag), spec
        assert C.REAL_READOUTS[spec.readout][1] == tower
        with torch.device("meta"):
            model = open_clip.create_model(spec.model, pretrained=None, device="meta")
        assert is_tower(model) and not (D.is_vit(model) and D.is_timm_convnet(model))
        assert tuple(model.visual.image_size) == (size, size) and D.tower_input_multiple(model) == multiple
    assert C.REAL_READOUTS["maskclip-resized"][0] == {"mode": "maskclip"}
    assert C.REAL_READOUTS["convnext-head-resized"][0] == {"mode": "tokens"}


def test_openai_tag_on_a_local_file_builds_quickgelu(monkeypatch, tmp_path):
    """OpenAI's ViT-B/16 was trained with QuickGELU: a local file loaded as the 'openai' tag must get it."""
    seen = []

    def fake_create(name, pretrained=None, device="cpu", force_quick_gelu=False):
        seen.append((name, force_quick_gelu))
        raise RuntimeError("stop here")

    monkeypatch.setattr(open_clip, "create_model_and_transforms", fake_create)
    weights = tmp_path / "ViT-B-16.openai.bin"
    weights.write_bytes(b"not needed")
    for tag in ("openai", None):
        with pytest.raises(RuntimeError, match="stop here"):
            clip.load("ViT-B-16", pretrained=weights, tag=tag)
    spec = FT.REAL_TEACHERS["dense_teacher"]
    with pytest.raises(RuntimeError, match="stop here"):
        clip.load(spec.model, pretrained=weights, tag=spec.tag)
    assert seen == [("ViT-B-16", True), ("ViT-B-16", False), (spec.model, False)]


def test_short_side_size_by_hand():
    assert D.short_side_size(440, 640, 224, 16) == (224, 320)     # 640 * 224 / 440 = 325.8 -> 320
    assert D.short_side_size(440, 640, 320, 32) == (320, 480)     # 465.5 -> 15 strides
    assert D.short_side_size(200, 352, 224, 16) == (224, 400)     # 394.2 -> 400
    assert D.short_side_size(48, 32, 224, 16) == (336, 224)       # portrait: the width is the short side
    with pytest.raises(ValueError, match="positive"):
        D.short_side_size(0, 10, 224, 16)


# ------------------------------------------------------------------ the teacher dir


def test_teacher_dir_names_one_file_per_role(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a folder"):
        FT.teacher_dir_files(tmp_path / "absent")
    with pytest.raises(FileNotFoundError, match="ViT-B-16.openai.safetensors"):
        FT.teacher_dir_files(tmp_path)
    (tmp_path / "ViT-B-16.openai.bin").write_bytes(b"")
    (tmp_path / "openess-synthetic-dense.pt").write_bytes(b"")
    assert FT.teacher_dir_files(tmp_path) == {"maskclip": ("real", tmp_path / "ViT-B-16.openai.bin"),
                                             "dense_teacher": ("bundled", tmp_path / "openess-synthetic-dense.pt")}
    (tmp_path / "convnext_large_d_320.laion2b_s29b_b131k_ft_soup.safetensors").write_bytes(b"")
    with pytest.raises(ValueError, match="2 weights files for the 'dense_teacher' role"):
        FT.teacher_dir_files(tmp_path)


def test_fetch_names_each_download_as_the_teacher_dir_expects(monkeypatch, tmp_path):
    hub = {"timm/vit_base_patch16_clip_224.openai/": tmp_path / "vit" / "open_clip_model.safetensors",
           "laion/CLIP-convnext_large_d_320.laion2B-s29B-b131K-ft-soup/": tmp_path / "cnx" / "open_clip_pytorch_model.bin"}
    for repo, path in hub.items():
        path.parent.mkdir()
        path.write_bytes(repo.encode())
    monkeypatch.setattr(open_clip.pretrained, "download_pretrained", lambda cfg: str(hub[cfg["hf_hub"]]))
    written = {role: FT.fetch_real_teacher(role, tmp_path / "teachers") for role in FT.REAL_TEACHERS}
    assert {r: p.name for r, p in written.items()} == {
        "maskclip": "ViT-B-16.openai.safetensors",
        "dense_teacher": "convnext_large_d_320.laion2b_s29b_b131k_ft_soup.bin"}
    assert written["maskclip"].read_bytes() == b"timm/vit_base_patch16_clip_224.openai/"
    assert FT.teacher_dir_files(tmp_path / "teachers") == {r: ("real", p) for r, p in written.items()}
    assert not list((tmp_path / "teachers").glob("*.partial"))


# ------------------------------------------------------------------ each role reads its own backbone


def test_each_role_loads_its_backbone_and_reads_it_out_its_own_way(tiny_registry):
    files, models = tiny_registry["files"], tiny_registry["models"]
    params = C.CacheParams(n_superpixels=8, dataset="dsec11")
    teachers = FT.load_teacher_dir(tiny_registry["dir"], params)
    images = torch.rand(2, 3, 32, 48)                           # a toy frame: resized to the towers' sizes

    vit, convnext = teachers["maskclip"], teachers["dense_teacher"]
    for role, teacher in teachers.items():                     # the weights are the file's
        for k, v in models[role].state_dict().items():
            torch.testing.assert_close(teacher.model.state_dict()[k], v, msg=f"{role}: {k}")
    # MaskCLIP on the ViT, on the frame resized to short side 224 (grid 21 x 14 patches of 16 px)
    ref = clip.dense_features(models["maskclip"], F.interpolate(images, size=(224, 336), mode="bilinear",
                                                                 align_corners=False), mode="maskclip")
    got = vit.dense_features(images)
    assert got.shape == (2, 48, 14, 21)
    torch.testing.assert_close(got, ref, atol=1e-4, rtol=1e-4)
    tokens = clip.dense_features(models["maskclip"], F.interpolate(images, size=(224, 336), mode="bilinear",
                                                                    align_corners=False), mode="tokens")
    assert not torch.allclose(got, tokens, atol=1e-3)          # the check tells the readouts apart
    # FC-CLIP's head at every location of the ConvNeXt, short side 320 (grid 10 x 15 of 32 px)
    with torch.no_grad():
        x = D.normalize_images(models["dense_teacher"], F.interpolate(images, size=(320, 480), mode="bilinear",
                                                                     align_corners=False))
        fmap = models["dense_teacher"].visual.trunk.forward_features(x)
        B, Cf, h, w = fmap.shape
        vectors = fmap.permute(0, 2, 3, 1).reshape(B * h * w, Cf, 1, 1)   # FC-CLIP's "fake 2-D input"
        vis = models["dense_teacher"].visual
        ref = vis.head(vis.trunk.head(vectors)).reshape(B, h, w, -1).permute(0, 3, 1, 2)
    got = convnext.dense_features(images)
    assert got.shape == (2, 32, 10, 15)
    torch.testing.assert_close(got, ref, atol=1e-4, rtol=1e-4)
    # pseudo-labels: the class scores upsampled to the label size, then argmax
    text = vit.text_embeddings("dsec11")
    ref_text = clip.text_embeddings(models["maskclip"], open_clip.get_tokenizer(TINY["maskclip"][0]), "dsec11")
    torch.testing.assert_close(text, ref_text)
    scores = torch.einsum("bdhw,cd->bchw", F.normalize(vit.dense_features(images), dim=1), F.normalize(text, dim=1))
    ref_pl = F.interpolate(scores, size=(32, 48), mode="bilinear", align_corners=False).argmax(1)
    assert torch.equal(vit.pseudo_labels(vit.dense_features(images), text, (32, 48)), ref_pl)
    # what the provenance records
    for role, teacher in teachers.items():
        spec = FT.REAL_TEACHERS[role]
        assert teacher.readout == spec.readout and not teacher.standin
        assert teacher.source == {"model": spec.model, "tag": spec.tag, "file": files[role].name,
                                  "sha256": file_sha256(files[role]), "readout": spec.readout,
                                  "input_short_side": {"maskclip": 224, "dense_teacher": 320}[role]}


def test_a_backbone_wired_to_the_wrong_role_is_refused(monkeypatch, teacher_dir):
    patch_registry(monkeypatch)
    monkeypatch.setitem(FT.REAL_TEACHERS, "maskclip", replace(FT.REAL_TEACHERS["maskclip"], model=TINY["dense_teacher"][0]))
    with pytest.raises(ValueError, match="not a vit tower"):
        FT.load_real_teacher("maskclip", teacher_dir["files"]["dense_teacher"])


def test_params_record_a_real_teachers_readout(tiny_registry):
    params = C.CacheParams()
    teachers = FT.load_teacher_dir(tiny_registry["dir"], params)
    real = C.with_teacher_readouts(params, teachers)
    assert (real.maskclip_readout, real.dense_readout) == ("maskclip-resized", "convnext-head-resized")
    bundled = {"maskclip": FT.standin_teacher("a"), "dense_teacher": FT.standin_teacher("b")}
    assert C.with_teacher_readouts(params, bundled) == params
    assert C.real_teacher_tag(bundled) is None and C.real_teacher_tag(teachers).startswith("real-")
    with pytest.raises(ValueError, match="real backbone's readout"):
        C.with_teacher_readouts(real, bundled)


# ------------------------------------------------------------------ openess reproduce --teacher-dir


def test_reproduce_with_a_teacher_dir_of_real_backbones(tiny_registry, toy_splits, tmp_path, monkeypatch):
    out, run = reproduce_on_toy_splits(toy_splits, tmp_path, monkeypatch, "--teacher-dir", str(tiny_registry["dir"]))
    files = tiny_registry["files"]
    for role in ("maskclip", "dense_teacher"):
        spec = FT.REAL_TEACHERS[role]
        entry = run["teachers"][role]
        assert (entry["model"], entry["tag"], entry["readout"]) == (spec.model, spec.tag, spec.readout)
        assert entry["sha256"] == file_sha256(files[role]) and entry["file"] == files[role].name
    assert run["readouts"] == {"maskclip": "maskclip-resized", "dense_teacher": "convnext-head-resized"}
    assert run["standin_teachers"] is False
    # the real-teacher cache has its own file and key, beside the bundled teachers' one
    caches = sorted((tmp_path / "cache").glob("train-*.teacher_cache.h5"))
    assert len(caches) == 1 and "-real-" in caches[0].name and caches[0] != C.default_cache_path(toy_splits["train"])
    prov = C.read_provenance(caches[0])
    with SampleFile(toy_splits["train"]) as sf:
        size = (sf.height, sf.width)
    bundled = {r: FT.load_teacher(r, image_size=size, readout=C.CacheParams().readout(r)) for r in FT.TEACHER_ROLES}
    bundled_prov = C.provenance(toy_splits["train"], C.CacheParams(n_superpixels=8, dataset="dsec11"),
                                C.with_frame_teacher(bundled, C.CacheParams()))
    assert C.provenance_key(prov) != C.provenance_key(bundled_prov)
    # the cached text embeddings are each backbone's own width: a swapped role would show here
    cache = C.TeacherCache(caches[0])
    assert cache.text_embeddings["maskclip"].shape[1] == 48 and cache.text_embeddings["dense_teacher"].shape[1] == 32
    # its checkpoints are its own too: a bundled-teacher run in the same --out never resumes them
    assert all("real-" in p.name for p in (out / "checkpoints").glob("*.pt"))


def test_input_sizes_of_a_dsec_frame():
    """640×440 becomes 320×224 for ViT-B/16 and 480×320 for the ConvNeXt (docs/build.py quotes these)."""
    assert D.short_side_size(440, 640, 224, 16) == (224, 320) and D.short_side_size(440, 640, 320, 32) == (320, 480)
