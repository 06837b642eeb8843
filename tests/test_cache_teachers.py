"""The cache's teacher choices (issue 14): F2E frame teacher ssl | dense | vit, and each CLIP
teacher's pseudo-labels from the readout chosen on its held-out teacher frames."""
import json
import warnings
from dataclasses import asdict

import pytest
import torch

from openess_lite import DATA_DIR
from openess_lite import cache as C
from openess_lite import frozen_teachers as FT
from openess_lite import clip
from openess_lite.clip.teacher import READOUTS
from openess_lite.models import frame_encoder as FE

from toy_data import H, W, make_toy_split, toy_teachers


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    return make_toy_split(tmp_path_factory.mktemp("split") / "toy.h5", n=4, seed=3, events_right_only=False)


@pytest.fixture(scope="module")
def teachers():
    return toy_teachers(H, W)


@pytest.mark.parametrize("name", ["openess-synthetic-vit", "openess-synthetic-dense"])
def test_fallback_readout_is_the_bundled_cards_held_out_choice(name, tmp_path):
    """Without teacher_card.json the cache falls back to the readout the bundled card chose."""
    expected = json.loads((DATA_DIR / "teacher_card.json").read_text())[name]["chosen_readout"]
    assert FT.chosen_readout(name, card_json=tmp_path / "absent.json") == expected
    assert expected in READOUTS


def test_chosen_readout_reads_teacher_card_json(tmp_path):
    path = tmp_path / "teacher_card.json"
    path.write_text(json.dumps({"openess-synthetic-dense": {"chosen_readout": "tokens-win48", "miou": 1.0}}))
    assert FT.chosen_readout("openess-synthetic-dense", card_json=path) == "tokens-win48"
    assert FT.chosen_readout("dense_teacher", card_json=path) == "tokens-win48"          # a cache role works too
    assert FT.chosen_readout("openess-synthetic-vit", card_json=path) == FT.FALLBACK_READOUTS["openess-synthetic-vit"]
    path.write_text(json.dumps({"openess-synthetic-dense": {"chosen_readout": "nonsense"}}))
    with pytest.raises(ValueError, match="nonsense"):
        FT.chosen_readout("openess-synthetic-dense", card_json=path)
    with pytest.raises(ValueError, match="no chosen readout"):
        FT.chosen_readout("some-other-clip", card_json=path)


def test_cache_params_record_the_readout_itself_and_the_frame_teacher():
    p = C.CacheParams()
    assert p.frame_teacher == "ssl" and p.frame_role == "frame_ssl"
    assert p.dense_readout == FT.chosen_readout("openess-synthetic-dense")
    assert p.maskclip_readout == FT.chosen_readout("openess-synthetic-vit")
    assert C.CacheParams(**json.loads(json.dumps(asdict(p)))) == p   # run.json round trip
    assert C.CacheParams(frame_teacher="dense_teacher").frame_teacher == "dense"                 # legacy names
    assert C.CacheParams(frame_teacher="maskclip", dense_readout="default").frame_role == "maskclip"
    with pytest.raises(ValueError, match="frame teacher"):
        C.CacheParams(frame_teacher="dino")
    with pytest.raises(ValueError, match="dense_readout"):
        C.CacheParams(dense_readout="tokens-win7")


def test_frame_teacher_choice_sets_the_frame_features_and_the_key(split, teachers, tmp_path):
    paths = {}
    for choice in ("ssl", "dense", "vit"):
        params = C.CacheParams(n_superpixels=6, frame_teacher=choice)
        paths[choice] = C.build_cache(split, tmp_path / f"{choice}.h5", params, teachers=teachers, progress=False)
    caches = {k: C.TeacherCache(p) for k, p in paths.items()}
    torch.testing.assert_close(caches["dense"].frame_features, caches["dense"].clip_features["dense_teacher"])
    torch.testing.assert_close(caches["vit"].frame_features, caches["vit"].clip_features["maskclip"])
    assert caches["ssl"].frame_features.shape[1:] == (16, -(-H // 4), -(-W // 4))
    # the SSL teacher is in the provenance only when it is used; every choice has its own key
    assert "frame_ssl" in caches["ssl"].provenance["teachers"]
    assert "frame_ssl" not in caches["dense"].provenance["teachers"]
    keys = {C.provenance_key(c.provenance) for c in caches.values()}
    assert len(keys) == 3
    # the rest of the cache does not depend on the frame teacher
    for role in ("maskclip", "dense_teacher"):
        assert torch.equal(caches["ssl"].pseudo_labels[role], caches["dense"].pseudo_labels[role])


def test_readout_is_part_of_the_key(split, teachers, tmp_path):
    a = C.provenance(split, C.CacheParams(dense_readout="tokens-win32"), teachers)
    b = C.provenance(split, C.CacheParams(dense_readout="tokens-whole"), teachers)
    assert C.provenance_key(a) != C.provenance_key(b)


def test_load_teacher_by_readout_name_matches_the_card_evaluation():
    # the chosen readout through the cache's teacher == the teacher card's two calls, written out
    if not FT.teachers_available():
        pytest.skip("bundled CLIP teachers not present")
    g = torch.Generator().manual_seed(0)
    images = torch.rand(1, 3, 40, 56, generator=g)
    t = FT.load_teacher("dense_teacher", image_size=(40, 56), readout="tokens-win32")
    model, _, _ = clip.load("openess-synthetic-dense")
    fkw, lkw = READOUTS["tokens-win32"]
    feats = clip.dense_features(model, images, **fkw)
    assert feats.shape[-2:] == (40, 56)                         # sliding windows: full resolution
    text = t.text_embeddings("synthetic")               # the readout is under test, not the prompts
    want = clip.pseudo_labels(clip.dense_logits(feats, text, **lkw), (40, 56))
    got = t.pseudo_labels(t.dense_features(images), text, (40, 56))
    assert torch.equal(got, want.long())


def test_missing_frame_teacher_names_the_command_or_warns_for_a_standin(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="openess train-frame-teacher --export"):
        FT.load_frame_teacher_role(tmp_path / "none.pt")
    monkeypatch.setattr(FE, "DATA_DIR", tmp_path)                 # no bundled file there
    with pytest.raises(FileNotFoundError, match="openess train-frame-teacher --export"):
        FT.load_frame_teacher_role(allow_standin=False)
    with pytest.warns(UserWarning, match="STAND-IN"):
        standin = FT.load_frame_teacher_role()
    assert standin.standin and standin.dense_features(torch.rand(1, 3, 16, 20)).shape == (1, 128, 4, 5)


def test_bundled_frame_teacher_loads_when_present():
    if not FT.frame_teacher_available():
        pytest.skip("data/synthetic/frame_teacher_ssl.pt not bundled yet (openess train-frame-teacher --export)")
    with warnings.catch_warnings():
        warnings.simplefilter("error")                           # no stand-in warning
        t = FT.load_frame_teacher_role()
    assert not t.standin and t.dense_features(torch.rand(1, 3, 112, 160)).shape[-2:] == (28, 40)
