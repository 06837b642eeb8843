"""Every option and input of ``openess reproduce``, ``openess train`` and ``openess efficient-study``
is checked before the first expensive step: a bad option is one argparse-style line naming it
(exit status 2), a bad file an error naming the file, the sample and the remedy; nothing is built."""
import shutil
import time

import h5py
import numpy as np
import pytest

from openess_lite import cache as C
from openess_lite import cli
from openess_lite import train as T
from openess_lite import train_config as TC
from openess_lite.commands import efficient_study, reproduce, validate
from openess_lite.commands import train as train_command
from openess_lite.datasets.checks import check_split_content
from openess_lite.datasets.synthetic_split import split_path
from toy_data import make_toy_split


@pytest.fixture
def no_work(monkeypatch):
    """Any expensive step (cache build, the zero-shot job, the study, training) fails the test."""
    def fail(*a, **kw):
        pytest.fail("work started before the inputs were checked")
    for module, names in ((reproduce, ("run", "run_frame_teachers", "run_efficient")),
                          (efficient_study, ("run_efficient",)), (train_command, ("build_cache", "train")),
                          (C, ("build_cache",))):
        for name in names:
            monkeypatch.setattr(module, name, fail)


def refused(capsys, argv) -> str:
    """Run the command, expect argparse's exit status 2, return its error line."""
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if "error:" in line]
    assert len(lines) == 1
    return lines[0]


@pytest.mark.parametrize("options, names", [
    (["--steps", "-5"], ["--steps", "-5"]),
    (["--steps", "0"], ["--steps"]),
    (["--superpixels", "0"], ["--superpixels"]),
    (["--threads", "0"], ["--threads"]),
    (["--seeds", "0", "0"], ["--seeds", "distinct"]),
    (["--seeds", "-1"], ["--seeds"]),
    (["--seed", "1", "--seeds", "0", "1"], ["--seed", "--seeds"]),
    (["--frame-teacher", "dense", "--frame-teachers", "ssl", "vit"], ["--frame-teacher", "--frame-teachers"]),
    (["--frame-teachers", "ssl", "ssl"], ["--frame-teachers", "distinct"]),
    (["--protocol", "efficient", "--steps", "5"], ["--steps", "--protocol efficient"]),
    (["--protocol", "efficient", "--seeds", "0", "1"], ["--seeds", "--protocol efficient"]),
    (["--protocol", "efficient", "--setting", "frame2recon"], ["--setting", "--protocol efficient"]),
    (["--protocol", "efficient", "--export", "m.pt"], ["--export", "--protocol efficient"]),
    (["--protocol", "efficient", "--bundle"], ["--bundle", "--protocol efficient"]),
    (["--protocol", "efficient", "--superpixels", "50"], ["--superpixels", "--protocol efficient"]),
    (["--test", "x.h5"], ["--test", "--data synthetic"]),
], ids=lambda v: " ".join(v) if isinstance(v, list) and v and v[0].startswith("--") else None)
def test_reproduce_refuses_bad_or_conflicting_options(options, names, tmp_path, capsys, no_work):
    line = refused(capsys, ["reproduce", *options, "--out", str(tmp_path / "out")])
    assert line.startswith("openess reproduce: error: argument ")
    for name in names:
        assert name in line, line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("options, names", [
    (["--stop-after", "-1"], ["--stop-after"]),
    (["--stop-after", "0"], ["--stop-after"]),
    (["--checkpoint-every", "0"], ["--checkpoint-every"]),
    (["--threads", "0"], ["--threads"]),
    (["--steps", "-5"], ["--steps"]),
    (["--batch-size", "0"], ["--batch-size"]),
    (["--lr", "0"], ["--lr"]),
    (["--test-cache", "c.h5"], ["--test-cache", "--test"]),
])
def test_train_refuses_bad_or_conflicting_options(options, names, toy_splits, capsys, no_work):
    line = refused(capsys, ["train", "--data", str(toy_splits["train"]), *options])
    assert line.startswith("openess train: error: argument ")
    for name in names:
        assert name in line, line


@pytest.mark.parametrize("options, names", [
    (["--seeds", "1", "1"], ["--seeds"]),
    (["--threads", "0"], ["--threads"]),
    (["--pretrain-steps", "0"], ["--pretrain-steps"]),
    (["--superpixels", "0"], ["--superpixels"]),
    (["--budgets", "1.5"], ["--budgets"]),
    (["--epoch-scale", "0"], ["--epoch-scale"]),
])
def test_efficient_study_refuses_bad_options(options, names, tmp_path, capsys, no_work):
    line = refused(capsys, ["efficient-study", *options, "--out", str(tmp_path / "out")])
    assert line.startswith("openess efficient-study: error: argument ")
    for name in names:
        assert name in line, line


def test_a_namespace_without_a_parser_gets_a_value_error(tmp_path, no_work):
    """Called from Python (no parser registered), the same check raises ValueError."""
    parser = cli.argparse.ArgumentParser()
    reproduce.configure_parser(parser)
    args = parser.parse_args(["--steps", "-5", "--out", str(tmp_path)])
    del args.usage_error
    with pytest.raises(ValueError, match="argument --steps: must be >= 1, got -5"):
        reproduce.main(args)


# --- output and cache folders -----------------------------------------------------------------


def test_output_folder_under_a_file_is_refused(tmp_path, no_work):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(ValueError, match=rf"output folder --out {blocker}/results cannot be created: {blocker} is a file"):
        cli.main(["reproduce", "--out", str(blocker / "results")])
    with pytest.raises(ValueError, match=rf"output folder --out {blocker} is a file, not a folder"):
        cli.main(["reproduce", "--out", str(blocker)])


def test_unwritable_output_or_cache_folder_is_a_clear_error(tmp_path, monkeypatch, no_work):
    locked = tmp_path / "locked"
    locked.mkdir()
    real = validate.os.access
    monkeypatch.setattr(validate.os, "access", lambda p, mode: False if str(p) == str(locked) else real(p, mode))
    with pytest.raises(ValueError, match=rf"--out {locked}/results cannot be written: {locked} is not writable"):
        cli.main(["reproduce", "--out", str(locked / "results")])
    monkeypatch.setenv("OPENESS_CACHE_DIR", str(locked / "cache"))
    with pytest.raises(ValueError, match=r"teacher cache folder \(\$OPENESS_CACHE_DIR\) .* is not writable"):
        cli.main(["reproduce", "--out", str(tmp_path / "out")])


def test_export_or_train_out_that_is_a_folder_is_refused(tmp_path, toy_splits, no_work):
    with pytest.raises(ValueError, match=rf"--export {tmp_path} is a folder; give the path of a file"):
        cli.main(["reproduce", "--out", str(tmp_path / "out"), "--export", str(tmp_path)])
    with pytest.raises(ValueError, match=rf"--out {tmp_path} is a folder; give the path of a file"):
        cli.main(["train", "--data", str(toy_splits["train"]), "--out", str(tmp_path)])


# --- the content of --data / --test -----------------------------------------------------------


def damaged(src, dst, edit):
    """A copy of a sample file with ``edit(h5 file)`` applied (the writer would refuse it)."""
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


def event_of_sample(f, sample, k=3):
    return int(f["events_offsets"][sample]) + k


def unsort(f):
    e = event_of_sample(f, 2)
    f["events/t"][e] = f["events/t"][e - 1] - 5


def zero_polarity(f):
    f["events/p"][event_of_sample(f, 2)] = 0


def outside_sensor(f):
    f["events/x"][event_of_sample(f, 2)] = int(f.attrs["width"]) + 3


def label_out_of_range(f):
    labels = f["labels"][2]
    labels[4, 5] = 11
    f["labels"][2] = labels


@pytest.mark.parametrize("edit, problem", [
    (unsort, r"its events are not sorted by t \(event index 3 of the window has t="),
    (zero_polarity, r"polarity p=0, expected -1 or \+1"),
    (outside_sensor, r"x = 51 is outside the sensor \(width 48\)"),
    (label_out_of_range, r"label 11 is not a class of 'dsec11' \(ids 0..10, 255 = ignore\)"),
], ids=["unsorted", "polarity 0", "outside the sensor", "label out of range"])
@pytest.mark.parametrize("role", ["test", "data"])
def test_bad_samples_are_named_before_any_work(edit, problem, role, toy_splits, tmp_path, no_work):
    bad = damaged(toy_splits[{"test": "test", "data": "train"}[role]], tmp_path / "bad.h5", edit)
    files = {"data": toy_splits["train"], "test": toy_splits["test"], role: bad}
    message = rf"sample file {bad}: sample 2: {problem}.*openess synth"
    with pytest.raises(ValueError, match=message):
        cli.main(["reproduce", "--data", str(files["data"]), "--test", str(files["test"]), "--out", str(tmp_path / "o")])
    with pytest.raises(ValueError, match=message):
        cli.main(["train", "--data", str(files["data"]), "--test", str(files["test"])])
    with pytest.raises(ValueError, match=message):
        cli.main(["efficient-study", "--data", str(files["data"]), "--test", str(files["test"]),
                  "--out", str(tmp_path / "o")])


def test_train_refuses_a_test_file_of_another_class_set_before_the_cache(tmp_path, toy_splits, no_work):
    """A DDD17 (6-class) test file against an 11-class train split: refused, both files named."""
    ddd17 = damaged(toy_splits["test"], tmp_path / "ddd17_test.h5", lambda f: f.attrs.update(class_set="ddd17"))
    with pytest.raises(ValueError, match=r"class set 'dsec11' \(train .*train\.h5\) vs 'ddd17' \(test .*ddd17_test\.h5\)"):
        cli.main(["train", "--data", str(toy_splits["train"]), "--test", str(ddd17), "--steps", "1"])


def test_the_content_check_is_cheap_on_the_bundled_split():
    t0 = time.perf_counter()
    assert check_split_content(split_path("train")) == 240
    assert check_split_content(split_path("test")) == 80
    assert time.perf_counter() - t0 < 5          # about 0.4 s on the 2-core CI machine


def test_windows_that_start_below_the_previous_ones_end_are_fine(tmp_path):
    """Each window is sorted on its own: a window may start earlier than the previous one ended."""
    path = make_toy_split(tmp_path / "ok.h5", n=4, seed=3)
    with h5py.File(path) as f:
        t, offsets = f["events/t"][:], f["events_offsets"][:]
    assert (t[offsets[1:-1]] < t[offsets[1:-1] - 1]).any()
    assert check_split_content(path) == 4
    assert np.all(np.diff(offsets) >= 0)


def test_the_library_refuses_a_zero_checkpoint_interval_and_a_no_op_stop():
    """The same ranges hold for Python callers: no division by zero after step 1, no silent no-op."""
    with pytest.raises(ValueError, match="checkpoint_every must be >= 1"):
        TC.TrainConfig(checkpoint_every=0)
    with pytest.raises(ValueError, match="stop_after must be >= 1"):
        T.train(TC.TrainConfig(steps=2), None, stop_after=-1)
