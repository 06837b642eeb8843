"""The bundled-teacher training pieces: captions that never lie, the multi-positive loss, resumable training."""
import importlib
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from openess_lite import clip
from openess_lite.clip import teacher as CT
from openess_lite.recipes import teacher as T
from openess_lite.recipes import teacher_data as TD
from openess_lite.safe_io import CorruptFileError
from openess_lite.clip.prompts import DSEC11_VOCABULARY

L = importlib.import_module("openess_lite.clip.load")


@pytest.fixture(scope="module")
def bank():
    from openess_lite.synthetic import world
    return TD.render_frame_bank(world.TEACHER_SEEDS[:3], [0.0, 1.0], world=world)


def test_bank_comes_from_teacher_seeds_only(bank):
    from openess_lite.synthetic import world
    assert len(bank) == 6 and bank.rgb.shape == (6, 112, 160, 3)
    assert set(world.TEACHER_SEEDS[:3]).isdisjoint(world.TEST_SEEDS)


def test_captions_only_assert_what_the_crop_shows(bank):
    writer = TD.CaptionWriter(bank.colour_names, bank.subtype_names)
    rng = np.random.default_rng(0)
    size = CT.crop_size("openess-synthetic-vit")   # the tower's input size, from its open_clip config
    crops, captions, cap_f, crop_f = TD.make_caption_batch(rng, bank, writer, TD.rare_pixel_index(bank), 64,
                                                           crop_size=size)
    assert crops.shape == (64, 3, size, size) and 0 <= crops.min() and crops.max() <= 1
    assert len(captions) == 64 and all(isinstance(c, str) and c for c in captions)
    # a caption asserts only facts of its own crop (so the diagonal of the positives is true)
    assert not (cap_f & ~crop_f).any()
    pos = T.positives(cap_f, crop_f)
    assert pos.diag().all()
    # every caption names at least one class with a name from the paper's vocabulary or a sub-type
    names = {n for v in DSEC11_VOCABULARY.values() for n in v} | set(bank.subtype_names)
    assert all(any(n in c for n in names) for c in captions)


def test_captions_always_name_the_thin_classes_a_crop_shows():
    """With always_name, a caption never leaves out a person, pole or traffic sign that is in the crop."""
    writer = TD.CaptionWriter((), (), min_pixels=2, min_fraction=0.0)
    labels = np.array([[4, 4, 5, 5], [10, 10, 5, 5], [0, 0, 1, 1]], np.uint8)  # pole, sign, road, bg, building
    counts = writer.crop_counts(labels, np.full_like(labels, 255), np.full_like(labels, 255))
    for seed in range(50):
        _, facts = writer.caption(np.random.default_rng(seed), counts, labels.size, always_name=TD.THIN_CLASSES)
        assert {4, 10} <= set(facts)          # both thin classes, every time
        assert set(facts) & {0, 1, 5}          # on top of (not instead of) a drawn class
        assert set(facts) <= {0, 1, 4, 5, 10}  # and nothing that is not there
    no_thin = np.array([[5, 5], [0, 1]], np.uint8)
    counts = writer.crop_counts(no_thin, np.full_like(no_thin, 255), np.full_like(no_thin, 255))
    assert len(writer.caption(np.random.default_rng(0), counts, no_thin.size)[1]) >= 1


def test_crop_facts_by_hand():
    writer = TD.CaptionWriter(("red", "blue"), ("van",), min_pixels=2, min_fraction=0.0)
    labels = np.array([[8, 8, 5], [8, 5, 5]], np.uint8)      # 3 car pixels, 3 road pixels
    colour = np.array([[0, 0, 255], [1, 255, 255]], np.uint8)  # two red car pixels, one blue
    subtype = np.array([[0, 0, 0], [255, 255, 255]], np.uint8)
    counts = writer.crop_counts(labels, colour, subtype)
    assert counts[0][8] == 3 and counts[0][5] == 3
    facts = writer.crop_facts(counts, area=6)
    C, K = 11, 2
    assert facts[8] and facts[5] and not facts[3]
    assert facts[C + 8 * K + 0] and not facts[C + 8 * K + 1]  # red car yes (2 px), blue car no (1 px)
    assert facts[C + C * K + 8 * 1 + 0]                        # car of sub-type van


def test_positives_by_hand():
    cap = torch.tensor([[1, 0, 0], [1, 1, 0]], dtype=torch.bool)   # caption 0: fact 0; caption 1: facts 0, 1
    crop = torch.tensor([[1, 1, 0], [1, 0, 1]], dtype=torch.bool)  # crop 0 shows 0, 1; crop 1 shows 0, 2
    assert T.positives(cap, crop).tolist() == [[True, True], [True, False]]


def test_loss_with_identity_positives_is_clips_loss():
    torch.manual_seed(0)
    img, txt = F.normalize(torch.randn(6, 8), dim=1), F.normalize(torch.randn(6, 8), dim=1)
    scale = torch.tensor(10.0)
    ours = T.multi_positive_clip_loss(img, txt, torch.eye(6, dtype=torch.bool), scale)
    logits = scale * img @ txt.T
    clip_loss = 0.5 * (F.cross_entropy(logits, torch.arange(6)) + F.cross_entropy(logits.T, torch.arange(6)))
    assert torch.allclose(ours, clip_loss, atol=1e-5)
    # more positives can only lower the loss (more probability mass counts as correct)
    pos = torch.eye(6, dtype=torch.bool)
    pos[0, 1] = pos[1, 0] = True
    assert T.multi_positive_clip_loss(img, txt, pos, scale) < ours


def test_location_prior_and_auc_by_hand():
    labels = np.array([[[1, 2]], [[1, 3]], [[0, 3]]], np.uint8)
    assert TD.location_prior(labels).tolist() == [[1, 3]]
    scores, truth = np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1])
    pairs = [(s1 > s0) + 0.5 * (s1 == s0) for s1 in scores[truth == 1] for s0 in scores[truth == 0]]
    assert abs(T._roc_auc(scores, truth) - np.mean(pairs)) < 1e-12


def test_train_resume_export_and_load(bank, tmp_path, monkeypatch):
    cfg = T.TeacherTrainConfig(name="openess-synthetic-vit", out_dir=str(tmp_path), steps=2, batch_size=8,
                        warmup_steps=1, eval_every_s=1e9, val_frames=1)
    ckpt = T.train_teacher(cfg, bank=bank, log=lambda s: None)
    assert torch.load(ckpt, weights_only=False)["step"] == 2
    cfg.steps = 3  # resumes from step 2 and does one more
    ckpt = T.train_teacher(cfg, bank=bank, log=lambda s: None)
    state = torch.load(ckpt, weights_only=False)
    assert state["step"] == 3
    monkeypatch.setattr(L, "DATA_DIR", tmp_path)
    dest = T.export_teacher(ckpt, "openess-synthetic-vit", dest=tmp_path / "teacher_vit.pt")
    sd = torch.load(dest, weights_only=True)["state_dict"]
    assert all(v.dtype == torch.float16 for v in sd.values() if v.is_floating_point())
    model, _, _ = clip.load("openess-synthetic-vit")
    assert torch.allclose(model.visual.proj, state["model"]["visual.proj"].half().float())
    assert T.teacher_meta("openess-synthetic-vit", dest)["open_clip_config"] == CT.teacher_config("openess-synthetic-vit")


def test_weights_of_another_tower_size_name_the_config_they_need(tmp_path):
    """A kit export whose open_clip config differs from configs/NAME.json (a tower of another input size
    than the configured one, 48 against 64 px or the reverse) is refused with both configs named. Without
    the check it would load: open_clip interpolates the position embeddings to the configured grid, a
    silently different model."""
    name = "openess-synthetic-vit"
    configured = CT.teacher_config(name)["vision_cfg"]["image_size"]
    other_size = 48 if configured == 64 else 64
    other = CT.teacher_config(name)
    other["vision_cfg"]["image_size"] = other_size
    model, _ = CT.build_teacher(name)
    sd = model.state_dict()
    width = sd["visual.positional_embedding"].shape[1]
    sd["visual.positional_embedding"] = torch.zeros((other_size // 8) ** 2 + 1, width)  # patches + the class token
    path = tmp_path / "teacher_vit.pt"
    torch.save({"state_dict": sd, "openess_teacher": json.dumps({"open_clip_config": other})}, path)
    with pytest.raises(ValueError, match=rf'trained with the open_clip config .*"image_size": {other_size}.* '
                                         rf'says .*"image_size": {configured}'):
        clip.load(name, pretrained=path)


def test_a_truncated_checkpoint_is_set_aside_and_the_run_starts_afresh(bank, tmp_path):
    cfg = T.TeacherTrainConfig(name="openess-synthetic-vit", out_dir=str(tmp_path), steps=2, batch_size=8,
                               warmup_steps=1, eval_every_s=1e9, val_frames=1)
    ckpt = T.train_teacher(cfg, bank=bank, log=lambda s: None)
    cut = ckpt.read_bytes()[: ckpt.stat().st_size // 2]     # a copy that ran out of disk
    ckpt.write_bytes(cut)
    with pytest.raises(CorruptFileError, match=r"teacher training checkpoint .*last\.pt is truncated or corrupt"):
        T.export_teacher(ckpt, "openess-synthetic-vit", dest=tmp_path / "teacher_vit.pt")
    with pytest.raises(CorruptFileError, match="teacher weights .* is truncated or corrupt"):
        T.teacher_meta("openess-synthetic-vit", ckpt)
    logs = []
    with pytest.warns(UserWarning, match=r"last\.pt is truncated or corrupt.*Set aside as .*last\.pt\.corrupt"):
        ckpt = T.train_teacher(cfg, bank=bank, log=logs.append)
    assert ckpt.with_name("last.pt.corrupt").read_bytes() == cut and not any("resumed" in s for s in logs)
    assert torch.load(ckpt, weights_only=False)["step"] == 2                     # trained from step 0 again


def test_unknown_teacher_name():
    with pytest.raises(ValueError, match="unknown teacher"):
        CT.teacher_config("openess-synthetic-huge")
