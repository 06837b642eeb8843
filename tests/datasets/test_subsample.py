"""`openess dsec-subsample` / `ddd17-subsample`: contents, downscaling, resume, atomic output."""
import numpy as np
import pytest

from openess_lite import cli
from openess_lite.datasets import ddd17, dsec, subsample as S
from openess_lite.datasets.fixtures import write_ddd17_directory, write_dsec_sequence
from openess_lite.datasets.samples import EventSegDataset, SampleFile
from openess_lite.datasets.subsample_ddd17 import subsample_ddd17

N_EVENTS = 20_000


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    r = tmp_path_factory.mktemp("dsec_root")
    write_dsec_sequence(r, "zurich_city_13_a", duration_ms=125)
    write_dsec_sequence(r, "zurich_city_14_c", duration_ms=100, split_folder=False, seed=5)
    return r


@pytest.fixture(scope="module")
def ddd_root(tmp_path_factory):
    r = tmp_path_factory.mktemp("ddd_root")
    write_ddd17_directory(r, "dir0")
    return r


# -------------------------------------------------------------- downscale ----

def test_evenly_spaced_picks_first_and_last():
    np.testing.assert_array_equal(S.evenly_spaced(np.arange(10, 21), 3), [10, 15, 20])
    np.testing.assert_array_equal(S.evenly_spaced(np.arange(2), 5), [0, 1])
    with pytest.raises(ValueError, match="positive"):
        S.evenly_spaced(np.arange(3), 0)


def test_downscaling_matches_loops():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (12, 18, 3), dtype=np.uint8)
    labels = rng.integers(0, 11, (12, 18), dtype=np.uint8)
    small = S.downscale_frame(frame, 3)
    small_labels = S.downscale_labels(labels, 3)
    for i in range(4):
        for j in range(6):
            block = frame[3 * i:3 * i + 3, 3 * j:3 * j + 3].reshape(-1, 3).astype(float)
            np.testing.assert_array_equal(small[i, j], np.rint(block.mean(0)))
            assert small_labels[i, j] == labels[3 * i + 1, 3 * j + 1]  # the block's centre
    from openess_lite.events import make_events
    ev = make_events([0, 5, 17, 8], [0, 11, 3, 7], [1, 2, 3, 4], [1, -1, 1, -1])
    out = S.downscale_events(ev, 4, 12, 18)  # grid 3 x 4: x = 17 -> 4 falls off the edge
    np.testing.assert_array_equal(out["x"], [0, 1, 2])
    np.testing.assert_array_equal(out["y"], [0, 2, 1])
    with pytest.raises(ValueError, match="whole number"):
        S.downscale_frame(frame, 1.5)


# ------------------------------------------------------------------- DSEC ----

def _expected_dsec(root, name, i, scale):
    seq = dsec.DSECSequence(root, name)
    ev = S.downscale_events(seq.events_before(i, N_EVENTS), scale, 440, 640)
    frame = S.downscale_frame(seq.aligned_frame(i)[0], scale)
    return ev, frame, S.downscale_labels(seq.label(i), scale), seq.label_timestamp(i)


@pytest.mark.parametrize("scale", [1, 4])
def test_dsec_subsample_holds_exactly_the_windows_frames_and_labels(root, tmp_path, scale):
    out = S.subsample_dsec(root, tmp_path / "sub.h5", per_sequence=2, num_events=N_EVENTS, scale=scale,
                           progress=False)
    sf = SampleFile(out)
    assert (sf.height, sf.width) == (440 // scale, 640 // scale)
    assert sf.attrs["class_set"] == "dsec11" and sf.attrs["sequence_names"] == ["zurich_city_13_a", "zurich_city_14_c"]
    assert len(sf) == 4 and not (tmp_path / "sub.h5.parts").exists()
    for k in range(len(sf)):
        s = sf[k]
        name = sf.attrs["sequence_names"][s["sequence"]]
        seq = dsec.DSECSequence(root, name)
        i = int(np.nonzero(seq.labels.timestamps_us == s["timestamp_us"])[0][0])
        ev, frame, labels, ts = _expected_dsec(root, name, i, scale)
        np.testing.assert_array_equal(s["events"], ev)
        np.testing.assert_array_equal(s["frame"], frame)
        np.testing.assert_array_equal(s["labels"], labels)
    # evenly spread over the labels that have enough events before them: first and last of those
    seq = dsec.DSECSequence(root, "zurich_city_13_a")
    eligible = [i for i, t in enumerate(seq.labels.timestamps_us) if seq.events.index_at(t) >= N_EVENTS]
    picked = [s for s in sf.file["timestamps_us"][:2]]
    assert picked == [seq.labels.timestamps_us[eligible[0]], seq.labels.timestamps_us[eligible[-1]]]


def test_interrupted_run_resumes_without_redoing_finished_sequences(root, tmp_path, monkeypatch):
    out = tmp_path / "sub.h5"
    calls = []
    original = dsec.DSECSequence.aligned_frame

    def failing(self, i, **kw):
        calls.append(self.name)
        if self.name == "zurich_city_14_c":
            raise KeyboardInterrupt("simulated Ctrl-C")
        return original(self, i, **kw)

    monkeypatch.setattr(dsec.DSECSequence, "aligned_frame", failing)
    with pytest.raises(KeyboardInterrupt):
        S.subsample_dsec(root, out, per_sequence=2, num_events=N_EVENTS, scale=4, progress=False)
    parts = tmp_path / "sub.h5.parts"
    assert not out.exists() and not list(tmp_path.glob("sub.h5*.partial*"))  # no half-written output
    assert (parts / "zurich_city_13_a.h5").exists()
    assert not list(parts.glob("*.partial")) and not (parts / "zurich_city_14_c.h5").exists()

    calls.clear()
    monkeypatch.setattr(dsec.DSECSequence, "aligned_frame", lambda self, i, **kw: (calls.append(self.name), original(self, i, **kw))[1])
    S.subsample_dsec(root, out, per_sequence=2, num_events=N_EVENTS, scale=4, progress=False, keep_parts=True)
    assert calls == ["zurich_city_14_c"] * 2  # the finished sequence was not redone
    assert len(SampleFile(out)) == 4

    calls.clear()  # other settings: the kept parts do not match, so both sequences are rebuilt
    S.subsample_dsec(root, out, per_sequence=1, num_events=N_EVENTS, scale=4, progress=False)
    assert sorted(calls) == ["zurich_city_13_a", "zurich_city_14_c"] and len(SampleFile(out)) == 2


def test_cli_command_and_the_training_dataset(root, tmp_path, capsys):
    out = tmp_path / "cli.h5"
    rc = cli.main(["dsec-subsample", "--root", str(root), "--out", str(out), "--per-sequence", "1",
                   "--events", str(N_EVENTS), "--scale", "4", "--sequences", "zurich_city_13_a"])
    assert rc == 0 and "1 samples of 160x110" in capsys.readouterr().out
    item = EventSegDataset(out)[0]
    assert tuple(item["image"].shape) == (3, 110, 160) and tuple(item["labels"].shape) == (110, 160)


def test_unknown_or_missing_sequences_are_errors(root, tmp_path):
    with pytest.raises(ValueError, match="not a DSEC-Semantic sequence"):
        S.subsample_dsec(root, tmp_path / "x.h5", sequences=["zurich_city_42_q"], progress=False)
    with pytest.raises(FileNotFoundError, match="no DSEC-Semantic sequence of split 'train'"):
        S.subsample_dsec(root, tmp_path / "x.h5", split="train", progress=False)
    with pytest.raises(ValueError, match="lower --events"):
        S.subsample_dsec(root, tmp_path / "x.h5", num_events=10**9, progress=False)


# ------------------------------------------------------------------ DDD17 ----

def test_ddd17_subsample(ddd_root, tmp_path):
    out = subsample_ddd17(ddd_root, tmp_path / "ddd.h5", per_sequence=3, scale=2, progress=False)
    sf = SampleFile(out)
    assert (sf.height, sf.width) == (100, 176) and sf.attrs["class_set"] == "ddd17" and len(sf) == 3
    rec = ddd17.DDD17Directory(ddd_root / "dir0")
    for k in range(len(sf)):
        s = sf[k]
        j = [rec.label_timestamp_us(i) for i in range(len(rec))].index(s["timestamp_us"])
        np.testing.assert_array_equal(s["events"], S.downscale_events(rec.ess_events(j), 2, 200, 352))
        np.testing.assert_array_equal(s["labels"], S.downscale_labels(rec.ess_label(j), 2))
        np.testing.assert_array_equal(s["frame"], S.downscale_frame(rec.ess_frame(j), 2))
    rc = cli.main(["ddd17-subsample", "--root", str(ddd_root), "--out", str(tmp_path / "c.h5"),
                   "--per-sequence", "1"])
    assert rc == 0 and SampleFile(tmp_path / "c.h5").width == 352
