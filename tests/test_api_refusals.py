"""Inputs that used to give silently wrong numbers or a library-internal error now give a clear
``ValueError`` (or a warning that says what was done) naming the argument it is about."""
import re
import warnings

import numpy as np
import open_clip
import pytest
import torch

from openess_lite import cli
from openess_lite import events as E
from openess_lite import simulate as S
from openess_lite import widgets as WG
from openess_lite.clip import text_embeddings
from openess_lite.clip.dense import check_text_embeddings, pixel_text_cosine
from openess_lite.clip.teacher import build_teacher
from openess_lite.encodings import leaky_integration, poisson_encode, recon_input, time_coordinates, voxel_grid
from openess_lite.encodings.voxel import ess_voxel_chunks

HUGE = 6_900_000_000_000_000_000          # about 0.75 of int64's largest value, in µs


# ---------------------------------------------------------------------------- event timestamps
@pytest.mark.parametrize("t", [[1e30], [-1e30], [2.0 ** 63], [1.0, 9.3e18]])
def test_float_times_outside_int64_are_refused_naming_t(t):
    n = len(t)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                 # no RuntimeWarning on the way either
        with pytest.raises(ValueError, match=r"timestamps t .*int64"):
            E.make_events([0] * n, [0] * n, t, [1] * n)


def test_uint64_times_that_would_wrap_are_refused_naming_t():
    t = np.array([2 ** 63 + 5], np.uint64)             # alone: no unsorted pair to give it away
    with pytest.raises(ValueError, match=r"timestamps t .*int64"):
        E.make_events([0], [0], t, [1])
    arr = np.zeros(1, [("x", "u2"), ("y", "u2"), ("t", "u8"), ("p", "i1")])
    arr["t"], arr["p"] = 2 ** 64 - 1, 1
    with pytest.raises(ValueError, match=r"timestamps t .*int64"):
        E.from_structured(arr)
    ok = np.array([0, 2 ** 63 - 1], np.uint64)         # the largest int64 still fits
    assert E.make_events([0, 0], [0, 0], ok, [1, 1])["t"].tolist() == [0, 2 ** 63 - 1]


@pytest.mark.parametrize("field", ["x", "y", "t", "p"])
def test_text_fields_are_refused_naming_the_field(field):
    cols = {"x": [0], "y": [0], "t": [0], "p": [1]}
    cols[field] = np.array(["a"])
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        E.make_events(cols["x"], cols["y"], cols["t"], cols["p"])


# ---------------------------------------------------------------------------- spans that overflow
def huge_span_events():
    return E.make_events([0, 1], [0, 0], [-HUGE, HUGE], [1, 1])


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_voxel_grid_refuses_a_span_that_overflows_int64(backend):
    with pytest.raises(ValueError, match=r"span"):
        voxel_grid(huge_span_events(), 3, 1, 2, backend=backend)


def test_time_coordinates_and_chunks_refuse_a_span_that_overflows():
    with pytest.raises(ValueError, match=r"span"):
        time_coordinates(huge_span_events()["t"], 3)
    with pytest.raises(ValueError, match=r"span"):
        ess_voxel_chunks(huge_span_events(), 1, 2, 3, 1, 2)


def test_voxel_grid_of_the_largest_span_that_fits_is_right():
    ev = E.make_events([0, 1], [0, 0], [-2 ** 62, 2 ** 62 - 1], [1, 1])
    grid = voxel_grid(ev, 3, 1, 2, backend="numpy")
    assert grid[0, 0, 0] == 1 and grid[2, 0, 1] == 1 and float(grid.sum()) == 2


def test_leaky_integration_refuses_ages_that_overflow():
    with pytest.raises(ValueError, match=r"span"):
        leaky_integration(huge_span_events(), 1, 2)


# ---------------------------------------------------------------------------- leaky integration
@pytest.mark.parametrize("kwargs, name", [({"contrast": float("nan")}, "contrast"),
                                          ({"contrast": float("inf")}, "contrast"),
                                          ({"cutoff_hz": float("nan")}, "cutoff_hz"),
                                          ({"cutoff_hz": float("inf")}, "cutoff_hz")])
def test_leaky_integration_refuses_non_finite_parameters(kwargs, name):
    ev = E.make_events([0, 1], [0, 0], [0, 10], [1, -1])
    with pytest.raises(ValueError, match=name):
        leaky_integration(ev, 1, 2, **kwargs)


# ---------------------------------------------------------------------------- recon_input
@pytest.mark.parametrize("kwargs, name", [({"num_steps": 0}, "num_steps"), ({"num_steps": -1}, "num_steps"),
                                          ({"num_steps": 2.5}, "num_steps"), ({"num_bins": 0}, "num_bins"),
                                          ({"height": 0}, "height"), ({"width": 0}, "width")])
@pytest.mark.parametrize("empty", [False, True])
def test_recon_input_errors_name_their_argument(kwargs, name, empty):
    ev = E.empty() if empty else E.make_events([0, 1], [0, 0], [0, 10], [1, -1])
    args = {"height": 1, "width": 2, **kwargs}
    with pytest.raises(ValueError, match=rf"^{name} must"):
        recon_input(ev, **args)


@pytest.mark.parametrize("kwargs, name", [({"num_chunks": 0}, "num_chunks"),
                                          ({"events_per_chunk": 0}, "events_per_chunk"),
                                          ({"num_bins": 0}, "num_bins"), ({"height": 0}, "height")])
def test_ess_voxel_chunks_errors_name_their_argument(kwargs, name):
    ev = E.make_events([0, 1], [0, 0], [0, 10], [1, -1])
    args = {"num_chunks": 2, "events_per_chunk": 1, "num_bins": 3, "height": 1, "width": 2, **kwargs}
    with pytest.raises(ValueError, match=rf"^{name} must"):
        ess_voxel_chunks(ev, **args)


# ---------------------------------------------------------------------------- spikes
def test_poisson_encode_accepts_numpy_integers():
    x = torch.tensor([0.0, 1.0, -1.0])
    g1, g2 = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    assert torch.equal(poisson_encode(x, np.int64(3), generator=g1), poisson_encode(x, 3, generator=g2))
    with pytest.raises(ValueError, match="num_steps"):
        poisson_encode(x, np.int64(0))
    with pytest.raises(ValueError, match="num_steps"):
        poisson_encode(x, np.bool_(True))


# ---------------------------------------------------------------------------- simulator memory guard
def two_frames(lo=0.0, hi=1.0, size=8):
    return np.stack([np.full((size, size), lo), np.full((size, size), hi)])


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_simulator_refuses_to_make_more_than_max_events(backend):
    with pytest.raises(ValueError, match=r"max_events") as err:
        S.frames_to_events(two_frames(), [0, 1000], contrast_threshold=1e-6, backend=backend)
    count = int(re.search(r"up to ([\d,]+) events", str(err.value)).group(1).replace(",", ""))
    assert count == 64 * 6_908_755                     # the count, said: 64 pixels x 6.9 M levels each
    # the same clip under a raised limit works, and a small limit can be hit by a modest clip
    ev = S.frames_to_events(two_frames(size=2), [0, 1000], contrast_threshold=1e-2, backend=backend,
                            max_events=10_000)
    assert len(ev) == 4 * 690
    with pytest.raises(ValueError, match=r"max_events=100\b"):
        S.frames_to_events(two_frames(size=2), [0, 1000], contrast_threshold=1e-2, backend=backend,
                           max_events=100)


def test_simulator_guard_counts_the_whole_clip_and_the_noise():
    frames = np.stack([np.full((2, 2), v) for v in (0.0, 1.0, 0.0)])       # 2 x 2760 events in all
    assert len(S.frames_to_events(frames, [0, 1000, 2000], contrast_threshold=1e-2, max_events=5520)) == 5520
    with pytest.raises(ValueError, match=r"max_events"):
        S.frames_to_events(frames, [0, 1000, 2000], contrast_threshold=1e-2, max_events=5519)
    with pytest.raises(ValueError, match=r"noise"):
        S.frames_to_events(np.zeros((2, 8, 8)), [0, 10 ** 6], noise_rate_hz=1e6, max_events=1000)
    sim = S.EventSimulator(8, 8, max_events=10)
    with pytest.raises(ValueError, match="max_events"):
        S.EventSimulator(8, 8, max_events=0)
    sim.reset(np.zeros((8, 8)), 0)
    with pytest.raises(ValueError, match="max_events=10"):
        sim.step(np.ones((8, 8)), 1000)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_simulator_refractory_period_holds_at_any_timestamp(backend):
    frames = np.stack([np.zeros((1, 1)), np.ones((1, 1))])      # 13 ON crossings at C = 0.5, 72 µs apart
    for t0 in (-2 ** 62, 2 ** 62 + 2 ** 61, 0):                  # the first two used to lose them all
        ev = S.frames_to_events(frames, [t0, t0 + 1000], 0.5, refractory_us=100, backend=backend)
        assert (ev["t"] - t0).tolist() == [72, 217, 362, 507, 651, 796, 941]   # every other one kept


def test_simulator_refuses_times_outside_int64():
    with pytest.raises(ValueError, match="timestamps_us must fit int64"):
        S.frames_to_events(two_frames(), [0.0, 1e30])
    with pytest.raises(ValueError, match="timestamps_us must fit int64"):
        S.frames_to_events(two_frames(), np.array([0, 2 ** 63 + 1], np.uint64))
    sim = S.EventSimulator(8, 8)
    with pytest.raises(ValueError, match="t_us"):
        sim.reset(np.zeros((8, 8)), 10 ** 30)
    sim.reset(np.zeros((8, 8)), -2 ** 62)
    with pytest.raises(ValueError, match="span"):
        sim.step(np.ones((8, 8)), 2 ** 62)                              # a step longer than int64


# ---------------------------------------------------------------------------- prompts
@pytest.fixture(scope="module")
def encoder():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return WG.PromptEncoder(templates=("a photo of a {}.",))


def test_prompt_encoder_many_refuses_duplicates_naming_them(encoder):
    with pytest.raises(ValueError, match=r"twice: \['car'\]"):
        encoder.many(["car", "tree", " car"])
    assert encoder.many(["car", "tree"]).shape[0] == 2


@pytest.mark.parametrize("bad", [[], None, "car", ["car", None], [3]])
def test_prompt_encoder_many_refuses_what_is_not_a_list_of_prompts(encoder, bad):
    with pytest.raises((ValueError, TypeError), match="prompt"):
        encoder.many(bad)


def test_similarity_map_refuses_none_and_nan_embeddings(encoder):
    feats = torch.randn(encoder("car").shape[0], 3, 4)
    with pytest.raises((ValueError, TypeError), match="prompt"):
        WG.similarity_map(None, {"input": torch.zeros(1, 3, 4)}, None, features=feats)
    nan = torch.full((feats.shape[0],), float("nan"))
    with pytest.raises(ValueError, match="not finite"):
        WG.similarity_map(None, {"input": torch.zeros(1, 3, 4)}, nan, features=feats)


def test_pixel_text_cosine_refuses_non_finite_text_embeddings():
    text = torch.randn(3, 8)
    text[1, 2] = float("nan")
    with pytest.raises(ValueError, match=r"text embedding.*1"):
        pixel_text_cosine(torch.randn(1, 8, 2, 2), text)


def test_check_text_embeddings_finds_identical_rows():
    text = torch.randn(4, 8)
    text[3] = text[1]
    check_text_embeddings(text)                       # identical rows are allowed unless asked
    with pytest.raises(ValueError, match=r"1 and 3"):
        check_text_embeddings(text, distinct=True)


def test_a_prompt_longer_than_the_text_context_warns_how_many_tokens_were_kept(tiny_clip):
    model, tok = tiny_clip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        text_embeddings(model, tok, ["car"], templates=("{}",))     # a short prompt: no warning
    with pytest.warns(UserWarning, match=r"100 tokens.*kept the first 30"):
        cut = text_embeddings(model, tok, ["word " * 100], templates=("{}",))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        same = text_embeddings(model, tok, ["word " * 30], templates=("{}",))
    assert torch.equal(cut, same)                     # what was kept is what the tower read


def test_the_stand_in_prompt_encoder_embeds_as_before_and_warns_on_long_prompts(monkeypatch):
    def missing(*args, **kwargs):
        raise FileNotFoundError("no bundled weights here")
    monkeypatch.setattr(WG.clip, "load", missing)
    with pytest.warns(UserWarning, match="STAND-IN"):
        enc = WG.PromptEncoder(templates=("a photo of a {}.",))
    assert enc.standin
    old_tokenizer = lambda texts: open_clip.tokenize(texts, context_length=32)    # noqa: E731
    before = text_embeddings(enc.model, old_tokenizer, ["red car"], templates=enc.templates)[0]
    assert torch.equal(enc("red car"), before)
    with pytest.warns(UserWarning, match="kept the first 30 tokens"):
        enc("car " * 50)


def test_text_embeddings_refuse_a_tower_that_gives_nan(tiny_clip):
    model, tok = tiny_clip
    broken = build_teacher("openess-synthetic-vit", seed=0)[0].eval()
    with torch.no_grad():
        broken.text_projection.fill_(float("nan"))
    with pytest.raises(ValueError, match=r"'car'.*not finite"):
        text_embeddings(broken, tok, ["car"], templates=("{}",))


# ---------------------------------------------------------------------------- synth sizes
@pytest.mark.parametrize("option", ["--height", "--width"])
@pytest.mark.parametrize("value", ["0", "-3", "15"])
def test_synth_refuses_a_size_below_the_worlds_minimum_in_one_line(option, value, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["synth", "--out", str(tmp_path), option, value])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert option in err and "16" in err and "Traceback" not in err
    assert not any(tmp_path.iterdir())                 # refused before any work


def test_predict_zero_shot_refuses_duplicate_text_embeddings():
    from openess_lite.evaluate import predict_zero_shot
    feats = torch.randn(1, 4, 3, 3)
    text = torch.randn(3, 4)
    assert predict_zero_shot(feats, text).shape == (1, 3, 3)
    with pytest.raises(ValueError, match="rows 0 and 2 are identical"):
        predict_zero_shot(feats, torch.stack([text[0], text[1], text[0]]))


@pytest.mark.parametrize("edit, named", [({"feat_dim": 8, "colour": "red"}, "colour"),
                                         ({"feat_dim": "wide"}, "feat_dim"),
                                         ({"feat_dim": 16}, "does not fit its weights")])
def test_load_model_names_an_edited_model_config(tmp_path, edit, named):
    from openess_lite.models import EventSegModel, ModelConfig, load_model, save_model
    cfg = ModelConfig(setting="frame2voxel", in_channels=5, frame_dim=8, text_dim=8, num_classes=3, feat_dim=8,
                      f2e_dim=8, network_kwargs={"base": 4, "levels": 2})
    path = save_model(tmp_path / "m.pt", EventSegModel(cfg))
    record = torch.load(path, weights_only=True)
    record["model_config"].update(edit)                        # an unknown field, a wrong type, a wrong size
    torch.save(record, path)
    with pytest.raises(ValueError, match=rf"m\.pt.*model_config.*{named}"):
        load_model(path)
