"""The playground callback (similarity maps), its widget glue, and the plotting helpers."""
import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from toy_data import H, W, make_toy_split

from openess_lite import events as E
from openess_lite import viz
from openess_lite import widgets as WG
from openess_lite.models import EventSegModel, ModelConfig

ONE_TEMPLATE = ("a photo of a {}.",)


@pytest.fixture(scope="module")
def encoder():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return WG.PromptEncoder(templates=ONE_TEMPLATE)


@pytest.fixture(scope="module")
def model(encoder):
    torch.manual_seed(0)
    D = encoder("car").shape[0]
    return EventSegModel(ModelConfig("frame2voxel", 5, 4, D, 11, feat_dim=8, f2e_dim=8,
                                     network_kwargs={"base": 4, "levels": 2})).eval()


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    path = make_toy_split(tmp_path_factory.mktemp("widgets") / "toy.h5", n=4, seed=3)
    return WG.load_samples(path, "frame2voxel", indices=(0, 2))


def test_similarity_map_matches_a_pixel_loop(model, samples, encoder):
    s = samples[0]
    sim = WG.similarity_map(model, s, "car", encoder=encoder)
    assert sim.shape == (H, W) and sim.dtype == np.float32
    with torch.no_grad():
        feats = model(s["input"][None].float())[0]
    t = encoder("car")
    for y, x in [(0, 0), (5, 17), (H - 1, W - 1)]:
        f = feats[:, y, x]
        expected = float(f @ t / (f.norm() * t.norm()))
        assert sim[y, x] == pytest.approx(expected, abs=1e-5)
    assert np.abs(sim).max() <= 1 + 1e-6


def test_similarity_peaks_where_the_prompt_is_the_feature(model, samples):
    feats = WG.event_text_features(model, samples[0])
    emb = feats[:, 7, 20] * 3.0                          # any length: only the direction counts
    sim = WG.similarity_map(model, samples[0], emb)
    assert sim[7, 20] == pytest.approx(1.0, abs=1e-5) and sim.max() == pytest.approx(1.0, abs=1e-5)
    same = WG.similarity_map(model, samples[0], emb, features=feats)
    np.testing.assert_allclose(same, sim, atol=1e-6)


def test_similarity_map_rejects_bad_input(model, samples, encoder):
    with pytest.raises(ValueError, match="non-empty string"):
        WG.similarity_map(model, samples[0], "   ", encoder=encoder)
    with pytest.raises(ValueError, match="needs an encoder"):
        WG.similarity_map(model, samples[0], "car")
    with pytest.raises(ValueError, match="'input'"):
        WG.similarity_map(model, {"frame": samples[0]["frame"]}, "car", encoder=encoder)
    with pytest.raises(ValueError, match="channels"):
        WG.similarity_map(model, samples[0], torch.ones(3))
    with pytest.raises(ValueError, match=r"\(D,\)"):
        WG.similarity_map(model, samples[0], torch.ones(2, 3))


def test_prompt_encoder_is_unit_length_memoised_and_distinguishes(encoder):
    a, b = encoder("red car"), encoder("vehicle")
    assert a.norm().item() == pytest.approx(1.0, abs=1e-5)
    assert encoder("red car") is a                        # memoised
    assert not torch.allclose(a, b)
    assert encoder.many(["red car", "vehicle"]).shape == (2, a.shape[0])
    # the prompt ensemble: one template = the normalised embedding of that single sentence
    with torch.no_grad():
        direct = F.normalize(encoder.model.encode_text(encoder.tokenizer(["a photo of a red car."])).float(), dim=-1)[0]
    torch.testing.assert_close(a, direct, atol=1e-5, rtol=0)


def test_mask_contrast_hand_example():
    s = np.array([[1.0, 0.0], [0.5, 0.5]])
    assert WG.mask_contrast(s, [[True, False], [False, False]]) == pytest.approx(1.0 - 1.0 / 3)
    assert np.isnan(WG.mask_contrast(s, np.zeros((2, 2), bool)))
    with pytest.raises(ValueError, match="differ in shape"):
        WG.mask_contrast(s, np.zeros(3, bool))


def test_playground_view_draws_four_panels(model, samples, encoder):
    out = WG.playground_view(model, samples[0], "truck", encoder=encoder)
    assert len(out["axes"]) == 4 and out["prompt"] == "truck"
    assert out["axes"][2].get_title().startswith("similarity")
    np.testing.assert_allclose(out["similarity"], WG.similarity_map(model, samples[0], "truck", encoder=encoder))
    plt.close("all")


def test_make_playground_follows_presets_and_survives_empty_prompts(model, samples, encoder):
    pg = WG.make_playground(model, samples, encoder, prompt="car")
    assert pg.last["prompt"] == "car"
    pg.preset_box.value = "vehicle"                      # a preset fills the prompt box and redraws
    assert pg.prompt_box.value == "vehicle" and pg.last["prompt"] == "vehicle"
    pg.sample_box.value = 1
    np.testing.assert_allclose(pg.last["similarity"],
                               WG.similarity_map(model, samples[1], "vehicle", encoder=encoder))
    pg.prompt_box.value = ""                             # no exception inside a widget callback
    assert pg.last is None
    with pytest.raises(ValueError, match="at least one sample"):
        WG.make_playground(model, [], encoder)
    plt.close("all")


def test_load_samples_fields_and_errors(samples, tmp_path):
    assert [s["index"] for s in samples] == [0, 2]
    assert samples[0]["input"].shape == (5, H, W) and samples[0]["frame"].shape == (H, W, 3)
    path = make_toy_split(tmp_path / "t.h5", n=2)
    with pytest.raises(ValueError, match="indices must be"):
        WG.load_samples(path, indices=(5,))


# --- viz ------------------------------------------------------------------------------------------


def test_event_picture_colours_and_raw_events_agree():
    ev = E.make_events([1, 1, 3], [0, 0, 2], [0, 1, 2], [1, 1, -1], height=4, width=5)
    img = viz.event_picture(events=ev, height=4, width=5)
    assert img.shape == (4, 5, 3)
    np.testing.assert_allclose(img[0, 1], [1, 0, 0])     # two ON events: full red
    np.testing.assert_allclose(img[2, 3], [0.5, 0.5, 1])  # one OFF event (half the max): light blue
    np.testing.assert_allclose(img[3, 4], [1, 1, 1])     # nothing: white
    frame = E.event_frame(ev, 4, 5)
    np.testing.assert_allclose(viz.event_picture(frame[None]), img)
    with pytest.raises(ValueError, match="exactly one"):
        viz.event_picture()
    with pytest.raises(ValueError, match="height and width"):
        viz.event_picture(events=ev)


def test_similarity_and_label_pictures():
    s = np.array([[0.0, 1.0], [0.5, 0.25]])
    rgb = viz.similarity_picture(s)
    assert rgb.shape == (2, 2, 3) and 0 <= rgb.min() and rgb.max() <= 1
    frame = np.zeros((2, 2, 3), np.uint8)
    np.testing.assert_allclose(viz.similarity_picture(s, frame, alpha=1.0), rgb)
    np.testing.assert_allclose(viz.similarity_picture(s, frame, alpha=0.0), 0.0)
    with pytest.raises(ValueError, match="differ in size"):
        viz.similarity_picture(s, np.zeros((3, 2, 3)))
    lab = viz.label_picture(np.array([[0, 8], [255, 5]]))
    assert lab.dtype == np.uint8 and tuple(lab[1, 0]) == (255, 255, 255) and tuple(lab[0, 1]) == (0, 0, 142)
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        viz.label_picture(np.zeros(3))


def test_show_helpers_draw(samples):
    s = samples[0]
    axes = viz.show_sample(s["frame"], s["input"], s["labels"], {"pred": s["labels"]})
    assert len(axes) == 4 and axes[3].get_title() == "pred"
    axes = viz.show_similarity(np.zeros((H, W)), s["frame"], s["input"], prompt="car")
    assert len(axes) == 3 and "car" in axes[2].get_title()
    viz.plot_per_class({"a": {"iou": [1.0, None]}}, ["x", "y"])
    with pytest.raises(ValueError, match="nothing to show"):
        viz.show_sample()
    plt.close("all")
