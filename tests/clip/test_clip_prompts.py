"""Prompt vocabularies, templates and class text embeddings."""
import pytest
import torch
import torch.nn.functional as F

from openess_lite.clip import prompts as P
from openess_lite.clip import text_embeddings
from openess_lite.datasets.labels import DDD17_NAMES, DSEC11_NAMES, DSEC11_TO_DDD17


def test_templates_are_maskclips_85():
    assert len(P.MASKCLIP_TEMPLATES) == 85
    assert P.MASKCLIP_TEMPLATES[0] == "a bad photo of a {}."
    assert P.MASKCLIP_TEMPLATES[-5:] == P.SCENE_TEMPLATES
    assert all(t.count("{}") == 1 for t in P.MASKCLIP_TEMPLATES)
    assert len(set(P.MASKCLIP_TEMPLATES)) == 85


def test_paper_vocabularies():
    assert tuple(P.DSEC11_VOCABULARY) == DSEC11_NAMES
    assert tuple(P.DDD17_VOCABULARY) == DDD17_NAMES
    assert sum(len(v) for v in P.DSEC11_VOCABULARY.values()) == 36  # the official FC-CLIP prompt list
    assert sum(len(v) for v in P.DDD17_VOCABULARY.values()) == 34
    assert P.DSEC11_VOCABULARY["background"] == ("sky",)
    # every DSEC name of a class lands in the DDD17 class that DSEC11_TO_DDD17 maps it to,
    # wherever DDD17 lists that name (DDD17 has no fence / wall / sidewalk names)
    ddd_of_name = {n: c for c, names in enumerate(P.DDD17_VOCABULARY.values()) for n in names}
    for c, names in enumerate(P.DSEC11_VOCABULARY.values()):
        for n in names:
            if n in ddd_of_name and n != "building":
                assert ddd_of_name[n] == DSEC11_TO_DDD17[c], (n, c)


def test_normalize_vocabulary_forms():
    assert P.normalize_vocabulary(["car", "tree"]) == {"car": ("car",), "tree": ("tree",)}
    assert P.normalize_vocabulary([("vehicle", "van"), "tree"]) == {"vehicle": ("vehicle", "van"),
                                                                   "tree": ("tree",)}
    assert P.normalize_vocabulary({"vehicle": ["car", "van"], "plant": "tree"}) == {
        "vehicle": ("car", "van"), "plant": ("tree",)}
    assert P.normalize_vocabulary("ddd17") == P.DDD17_VOCABULARY


@pytest.mark.parametrize("bad, match", [
    ([], "empty"),
    ({}, "empty"),
    ({"car": []}, "no names"),
    ({"car": ["car", ""]}, "non-empty string"),
    (["car", 3], "name or a non-empty tuple"),
    (["car", "car"], "twice"),
    ("cityscapes", "dataset name"),
    (42, "sequence or a mapping"),
])
def test_bad_vocabularies_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        P.normalize_vocabulary(bad)


@pytest.mark.parametrize("bad", [[], ["a photo of a car."], ["{} and {}"], [None]])
def test_bad_templates_raise(bad):
    with pytest.raises(ValueError, match="template"):
        P.check_templates(bad)


def test_text_embeddings_match_slow_loop(tiny_clip):
    model, tok = tiny_clip
    vocab = {"vehicle": ["car", "red van"], "plant": ["tree"]}
    templates = ["a photo of a {}.", "there is a {} in the scene."]
    fast = text_embeddings(model, tok, vocab, templates=templates)
    slow = []
    with torch.no_grad():
        for names in vocab.values():
            e = [F.normalize(model.encode_text(tok([t.format(n)]))[0], dim=0) for n in names for t in templates]
            slow.append(F.normalize(torch.stack(e).mean(0), dim=0))
    slow = torch.stack(slow)
    assert fast.shape == (2, 128)
    assert torch.allclose(fast, slow, atol=1e-5)
    assert torch.allclose(fast.norm(dim=1), torch.ones(2), atol=1e-5)


def test_text_embeddings_of_a_dataset_and_errors(tiny_clip):
    model, tok = tiny_clip
    emb = text_embeddings(model, tok, "dsec11", templates=P.SIMPLE_TEMPLATES)
    assert emb.shape == (11, 128)
    with pytest.raises(ValueError, match="empty"):
        text_embeddings(model, tok, [])
    with pytest.raises(ValueError, match="template"):
        text_embeddings(model, tok, ["car"], templates=["no placeholder"])
