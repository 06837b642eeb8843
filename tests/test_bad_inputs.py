"""Bad inputs give one clear error (or a warning and a rebuild), and nothing is lost."""
import hashlib
import json
import os
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from openess_lite import cache as C
from openess_lite import cli
from openess_lite import distill_data as DD
from openess_lite import events as E
from openess_lite import train as T
from openess_lite import train_config as TC
from openess_lite.datasets.samples import SampleFile, SampleWriter
from openess_lite.datasets.splits import resolve_splits
from openess_lite.experiments.annotation_free import run_annotation_free
from openess_lite.models import EventSegModel, ModelConfig, load_model, save_model
from openess_lite.models.frame_encoder import load_frame_teacher
from openess_lite.models.recon_net import load_recon_net
from openess_lite.safe_io import CorruptFileError
from test_safe_io import damaged_copies
from toy_data import make_toy_split, toy_teachers


def unsorted_events():
    # sorted except one event moved to the end: a binary search on it can miss the window's events
    t = np.array([100, 200, 300, 400, 500, 600, 700, 800, 900, 150])
    ev = E.empty(len(t))
    ev["t"], ev["p"] = t, 1
    return ev


def slow_slice_time(ev, t0, t1):
    return ev[(ev["t"] >= t0) & (ev["t"] < t1)]


@pytest.mark.parametrize("call", [lambda ev: E.slice_time(ev, 120, 250), lambda ev: E.slice_count(ev, 2, 250)],
                         ids=["slice_time", "slice_count"])
def test_slices_refuse_unsorted_timestamps(call):
    ev = unsorted_events()
    before = ev.copy()
    with pytest.raises(ValueError, match=r"not sorted: t\[8\]=900 > t\[9\]=150"):
        call(ev)
    assert np.array_equal(ev, before)                      # nothing changed in the caller's array
    # without the check the search answers quietly and wrongly: the reason for the check
    unchecked = E.slice_time(ev, 120, 250, check_sorted=False)
    assert len(unchecked) != len(slow_slice_time(ev, 120, 250))


def test_slices_agree_with_a_scan_on_sorted_events():
    rng = np.random.default_rng(3)
    t = np.sort(rng.integers(0, 1000, 500))
    ev = E.make_events(rng.integers(0, 9, 500), rng.integers(0, 9, 500), t, rng.choice([-1, 1], 500))
    for t0, t1 in [(0, 1000), (250, 251), (400, 300 + 400), (-5, 3), (999, 2000), (500, 500)]:
        for check in (True, False):
            assert np.array_equal(E.slice_time(ev, t0, t1, check_sorted=check), slow_slice_time(ev, t0, t1))
            before = ev[ev["t"] < t1]
            assert np.array_equal(E.slice_count(ev, 7, t1, check_sorted=check), before[-7:])


# --- sample files ------------------------------------------------------------------------------


def write_samples(path, *, n=3, height=8, width=12, class_set="dsec11", seed=0):
    """A small sample file written with the kit's writer (any class set and resolution)."""
    rng = np.random.default_rng(seed)
    with SampleWriter(path, height=height, width=width, dataset="test", class_set=class_set) as w:
        for i in range(n):
            k = 50
            ev = E.make_events(rng.integers(0, width, k), rng.integers(0, height, k),
                               np.sort(rng.integers(0, 1000, k)), rng.choice([-1, 1], k))
            labels = rng.integers(0, 5, (height, width)).astype(np.uint8)
            w.add(ev, rng.integers(0, 255, (height, width, 3), dtype=np.uint8), labels, 1000 + i)
    return path


def test_truncated_or_garbage_sample_file_names_file_and_remedy(tmp_path):
    good = write_samples(tmp_path / "good.h5")
    for kind, bad in damaged_copies(good, tmp_path).items():
        before = bad.read_bytes()
        with pytest.raises(CorruptFileError) as info:
            SampleFile(bad)
        msg = str(info.value)
        assert str(bad) in msg and "openess synth" in msg and "git checkout" in msg, (kind, msg)
        assert bad.read_bytes() == before                   # the damaged file is left as it was
    assert len(SampleFile(good)) == 3                        # and the good one still reads


def test_damaged_chunk_is_reported_with_the_sample(tmp_path):
    path = write_samples(tmp_path / "s.h5")
    with h5py.File(path, "r") as f:                         # where HDF5 put labels[1] (gzip chunk)
        info = f["labels"].id.get_chunk_info(1)
        offset, size = info.byte_offset, info.size
    data = bytearray(path.read_bytes())
    data[offset:offset + size] = b"\xff" * size
    path.write_bytes(bytes(data))
    sf = SampleFile(path)                                    # the metadata is intact: it opens
    assert sf[0]["labels"].shape == (8, 12)                  # sample 0 is fine
    with pytest.raises(CorruptFileError, match=r"s\.h5: cannot read sample 1 .*the file is damaged"):
        sf[1]
    with pytest.raises(CorruptFileError, match="cannot read labels"):
        sf.labels()


def test_sample_file_cut_short_while_written(tmp_path):
    path = write_samples(tmp_path / "s.h5")
    with h5py.File(path, "a") as f:                          # two frames where there are three samples
        frames = f["frames"][:2]
        del f["frames"]
        f["frames"] = frames
    with pytest.raises(ValueError, match=r"inconsistent .*'frames': 2.*cut short"):
        SampleFile(path)


# --- Ctrl-C ------------------------------------------------------------------------------------

FAKE_COMMAND = '''
from tqdm import tqdm


def configure_parser(parser):
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--no-resume", action="store_true")


def main(args):
    bar = tqdm(range(args.steps), desc="fake-train")   # bound to a name, as train.py's loop does
    for step in bar:
        if step == 4:
            raise KeyboardInterrupt   # what Ctrl-C raises in the middle of a step
'''


@pytest.fixture
def fake_command(tmp_path, monkeypatch):
    """A sub-command ``openess fake`` whose main is interrupted at step 4 of a tqdm loop."""
    (tmp_path / "fake_cmd.py").write_text(FAKE_COMMAND)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(cli.COMMANDS, "fake", ("fake_cmd", "a command that gets interrupted"))
    monkeypatch.setitem(cli.KEPT_ON_INTERRUPT, "fake", "its checkpoints are kept")
    return tmp_path


def test_ctrl_c_prints_one_line_with_the_resume_command(fake_command, capsys):
    code = cli.main(["fake", "--steps", "9", "--no-resume"])
    assert code == 130
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert "Traceback" not in err
    assert last.startswith("openess fake: interrupted in fake_cmd.py:")
    assert "main()" in last and "'fake-train' 4/9" in last and "its checkpoints are kept" in last
    assert last.endswith("Resume with: openess fake --steps 9")   # --no-resume would throw the work away


def test_ctrl_c_in_a_real_process_gives_no_traceback(fake_command):
    script = ("import sys; from openess_lite import cli; cli.COMMANDS['fake'] = ('fake_cmd', 'x'); "
              "sys.exit(cli.main(['fake', '--steps', '6']))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(fake_command), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr and "KeyboardInterrupt" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert "'fake-train' 4/6" in last and cli.NOT_KEPT in last and last.endswith("Resume with: openess fake --steps 6")


def test_where_it_stopped_names_the_kits_innermost_function():
    try:
        E.slice_time(E.empty(3), 0, 1, check_sorted=KeyboardInterruptOnRead())
    except KeyboardInterrupt as interrupt:
        where = cli.where_it_stopped(interrupt)
    assert where.startswith("in openess_lite/events.py:") and where.endswith("slice_time()")


class KeyboardInterruptOnRead:
    """A flag whose truth test raises KeyboardInterrupt: an interrupt inside the kit's own code."""

    def __bool__(self):
        raise KeyboardInterrupt


# --- openess reproduce --data A --test B ------------------------------------------------------


@pytest.mark.parametrize("test_kwargs, problem", [
    ({"class_set": "ddd17"}, r"class set 'dsec11' \(train .*a\.h5\) vs 'ddd17' \(test .*b\.h5\)"),
    ({"height": 10, "width": 12}, r"resolution 8x12 \(train .*a\.h5\) vs 10x12 \(test .*b\.h5\)"),
], ids=["class set", "resolution"])
def test_reproduce_refuses_a_test_file_of_another_layout(tmp_path, test_kwargs, problem):
    a = write_samples(tmp_path / "a.h5")
    b = write_samples(tmp_path / "b.h5", **test_kwargs)
    with pytest.raises(ValueError, match=problem):
        resolve_splits(str(a), str(b))
    out = tmp_path / "results"
    for protocol in ("annotation-free", "efficient"):       # both protocols refuse before any work
        with pytest.raises(ValueError, match=problem):
            cli.main(["reproduce", "--protocol", protocol, "--data", str(a), "--test", str(b), "--out", str(out),
                      "--no-progress", "--threads", "1"])
    assert not [p for p in out.rglob("*") if p.is_file()]    # refused before any file was written
    assert resolve_splits(str(a), str(write_samples(tmp_path / "c.h5", seed=1)))[1] == tmp_path / "c.h5"


# --- teacher cache -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def toy_cache(tmp_path_factory):
    d = tmp_path_factory.mktemp("cache")
    split = make_toy_split(d / "toy.h5", n=4, seed=5, events_per_sample=100)
    teachers = toy_teachers()
    params = C.CacheParams(n_superpixels=8)
    path = C.build_cache(split, d / "good.h5", params, teachers=teachers, progress=False)
    return {"split": split, "teachers": teachers, "params": params, "path": path}


def cache_arrays(path):
    c = C.TeacherCache(path)
    return {"superpixels": c.superpixels, "frame_features": c.frame_features, **{
        f"pl/{r}": v for r, v in c.pseudo_labels.items()}, **{f"cf/{r}": v for r, v in c.clip_features.items()}}


def test_truncated_or_garbage_cache_is_rebuilt_with_a_warning(toy_cache, tmp_path):
    expected = cache_arrays(toy_cache["path"])
    for kind, bad in damaged_copies(toy_cache["path"], tmp_path).items():
        with pytest.raises(ValueError, match=rf"{bad.name} is not a complete teacher cache .*truncated.*build_cache"):
            C.TeacherCache(bad)                              # never read as a cache
        with pytest.warns(UserWarning, match=rf"teacher cache .*{bad.name} is truncated.*rebuilding it"):
            path = C.build_cache(toy_cache["split"], bad, toy_cache["params"], teachers=toy_cache["teachers"],
                                 progress=False)
        rebuilt = cache_arrays(path)
        assert rebuilt.keys() == expected.keys(), kind
        for key in expected:                                  # the same cache as one built from scratch
            assert torch.equal(rebuilt[key], expected[key]), (kind, key)


def test_damaged_cache_chunk_fails_the_whole_load(toy_cache, tmp_path):
    path = tmp_path / "cache.h5"
    path.write_bytes(toy_cache["path"].read_bytes())
    with h5py.File(path, "r") as f:
        info = f["superpixels"].id.get_chunk_info(2)        # gzip-compressed: a bad chunk fails to inflate
    data = bytearray(path.read_bytes())
    data[info.byte_offset:info.byte_offset + info.size] = b"\x00" * info.size
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptFileError, match=rf"teacher cache .*cache\.h5 is damaged .*delete it: the next "):
        C.TeacherCache(path)


# --- exported models and training checkpoints --------------------------------------------------


def test_truncated_or_garbage_model_file_names_file_and_remedy(tmp_path):
    model = EventSegModel(ModelConfig("frame2voxel", 5, frame_dim=8, text_dim=8, num_classes=3, feat_dim=8, f2e_dim=8))
    good = save_model(tmp_path / "model.pt", model)
    assert isinstance(load_model(good)[0], EventSegModel)
    for kind, bad in damaged_copies(good, tmp_path).items():
        with pytest.raises(CorruptFileError) as info:
            load_model(bad)
        msg = str(info.value)
        assert f"model file {bad} is truncated or corrupt" in msg and f"openess reproduce --export {bad}" in msg, kind
    with pytest.raises(ValueError, match="not an exported openess-lite model"):   # a torch file, not ours
        torch.save([1, 2, 3], tmp_path / "list.pt")
        load_model(tmp_path / "list.pt")


# --- results/run.json --------------------------------------------------------------------------


def test_run_record_holds_no_absolute_path(toy_splits, tmp_path, monkeypatch):
    work = tmp_path / "work"                                  # the user's working directory
    work.mkdir()
    monkeypatch.chdir(work)
    train, test = toy_splits["train"], toy_splits["test"]     # data elsewhere on this machine
    command = f"openess reproduce --data {train} --test {test} --steps 1 --out {work / 'results'}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                       # stand-in teacher warnings
        run_annotation_free(str(train), test=str(test), steps=1, n_superpixels=8, out=work / "results",
                            methods=("openess",), progress=False, command=command, log=lambda *a: None)
    text = (work / "results" / "run.json").read_text()
    run = json.loads(text)
    assert str(tmp_path) not in text and str(Path.home()) + "/" not in text
    digest = hashlib.sha256(train.read_bytes()).hexdigest()[:16]         # by hand, not by the library
    assert run["train_file"] == f"train.h5 (sha256:{digest})"
    assert run["configs"]["openess"]["checkpoint"].startswith("results/checkpoints/frame2voxel_openess")
    assert (work / run["configs"]["openess"]["checkpoint"]).exists()     # relative to the working directory
    assert run["command"].startswith("openess reproduce --data 'train.h5 (sha256:") and "--out results" in run["command"]


def test_truncated_checkpoint_is_set_aside_and_the_run_starts_afresh(toy_cache, tmp_path):
    data = DD.load_distill_data(toy_cache["split"], toy_cache["path"], "frame2voxel", progress=False)
    cfg = TC.TrainConfig(steps=3, batch_size=2, warmup_steps=1, feat_dim=8, f2e_dim=8,
                        network_kwargs={"base": 4, "levels": 2}, checkpoint=str(tmp_path / "run.pt"))
    fresh = T.train(replace(cfg, checkpoint=str(tmp_path / "fresh.pt")), data, progress=False)
    T.train(cfg, data, progress=False)
    ckpt = tmp_path / "run.pt"
    cut = ckpt.read_bytes()[: ckpt.stat().st_size // 2]
    ckpt.write_bytes(cut)                                     # a checkpoint cut short (disk full, killed copy)
    with pytest.raises(CorruptFileError, match=r"training checkpoint .*run\.pt is truncated.*from step 0"):
        T.load_checkpoint(ckpt)
    with pytest.warns(UserWarning, match=r"run\.pt is truncated or corrupt.*Set aside as .*run\.pt\.corrupt"):
        again = T.train(cfg, data, progress=False)
    assert again.resumed_from == 0                            # not half-used: started from step 0
    assert [r["loss"] for r in again.history] == [r["loss"] for r in fresh.history]
    assert (tmp_path / "run.pt.corrupt").read_bytes() == cut  # nothing deleted
    assert T.load_checkpoint(ckpt)["step"] == 3               # and a good checkpoint in its place


def test_a_truncated_frame_teacher_or_recon_net_names_the_file_and_the_remedy(tmp_path):
    """Both bundled weight loaders read through safe_io: a cut file is a CorruptFileError that says
    what the file was and how to remake it, not torch's zip error."""
    cut = tmp_path / "cut.pt"
    torch.save({"x": torch.zeros(1000)}, cut)
    cut.write_bytes(cut.read_bytes()[:300])
    with pytest.raises(CorruptFileError, match="frame teacher .*openess train-frame-teacher --export"):
        load_frame_teacher(cut)
    with pytest.raises(CorruptFileError, match="ReconNet weights .*openess train-recon"):
        load_recon_net(cut)
    with pytest.raises(FileNotFoundError, match="openess train-recon"):
        load_recon_net(tmp_path / "missing.pt")


def test_a_gzip_compressed_model_file_loads_as_the_plain_one_and_a_cut_one_is_named(tmp_path):
    """The bundled event network is stored gzip-compressed (data/synthetic/ has a size budget):
    load_torch_file reads it transparently, and a cut compressed file is a CorruptFileError."""
    import gzip
    from openess_lite.safe_io import load_torch_file
    plain = tmp_path / "m.pt"
    torch.save({"w": torch.arange(1000.0)}, plain)
    packed = tmp_path / "m_gz.pt"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    assert torch.equal(load_torch_file(packed, "model", "x")["w"], torch.arange(1000.0))
    cut = tmp_path / "cut_gz.pt"
    cut.write_bytes(packed.read_bytes()[:200])
    with pytest.raises(CorruptFileError, match="model .*cut_gz.pt"):
        load_torch_file(cut, "model", "x")
