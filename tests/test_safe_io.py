"""safe_io: truncated / garbage files give one clear error naming the file; run records hold no
absolute path of this machine."""
import hashlib
import json
import os
import shlex

import h5py
import numpy as np
import pytest
import torch

from openess_lite.safe_io import (CorruptFileError, load_or_set_aside, load_torch_file, open_h5, portable_command,
                                  portable_path, portable_record, set_aside)


def damaged_copies(path, tmp_path):
    """The file cut to half its length, cut to nothing, and replaced by text."""
    data = path.read_bytes()
    out = {}
    for name, bytes_ in (("truncated", data[: len(data) // 2]), ("empty", b""), ("garbage", b"not a file " * 40)):
        p = tmp_path / f"{name}{path.suffix}"
        p.write_bytes(bytes_)
        out[name] = p
    return out


def test_load_torch_file_names_file_and_remedy(tmp_path):
    good = tmp_path / "good.pt"
    torch.save({"w": torch.arange(5000.0)}, good)
    assert torch.equal(load_torch_file(good, "checkpoint", "rerun")["w"], torch.arange(5000.0))
    for kind, bad in damaged_copies(good, tmp_path).items():
        with pytest.raises(CorruptFileError) as info:
            load_torch_file(bad, "training checkpoint", "delete it and rerun the training")
        msg = str(info.value)
        assert str(bad) in msg and "training checkpoint" in msg and "delete it and rerun" in msg, (kind, msg)
        assert isinstance(info.value, ValueError)
    with pytest.raises(FileNotFoundError, match="missing.pt does not exist; rerun"):
        load_torch_file(tmp_path / "missing.pt", "model", "rerun")


def test_open_h5_names_file_and_remedy(tmp_path):
    good = tmp_path / "good.h5"
    with h5py.File(good, "w") as f:
        f["a"] = np.arange(100_000)
    with open_h5(good, "cache", "rebuild") as f:
        assert f["a"][-1] == 99_999
    for kind, bad in damaged_copies(good, tmp_path).items():
        with pytest.raises(CorruptFileError, match="rebuild it") as info:
            open_h5(bad, "teacher cache", "rebuild it")
        assert str(bad) in str(info.value), kind


def test_set_aside_keeps_the_bytes(tmp_path):
    p = tmp_path / "ckpt.pt"
    p.write_bytes(b"half a checkpoint")
    aside = set_aside(p)
    assert not p.exists() and aside.name == "ckpt.pt.corrupt" and aside.read_bytes() == b"half a checkpoint"


def test_portable_path(tmp_path, monkeypatch):
    work = tmp_path / "work"
    (work / "results").mkdir(parents=True)
    outside = tmp_path / "elsewhere" / "train.h5"
    outside.parent.mkdir()
    outside.write_bytes(b"sample bytes")
    monkeypatch.chdir(work)
    assert portable_path(work / "results" / "ckpt.pt") == "results/ckpt.pt"
    assert portable_path("results/x.pt") == "results/x.pt"                  # relative: as given
    digest = hashlib.sha256(b"sample bytes").hexdigest()[:16]              # by hand, not by the library
    assert portable_path(outside) == f"train.h5 (sha256:{digest})"
    assert portable_path(tmp_path / "nowhere" / "dir") == "dir"


def test_portable_record_and_command_leave_no_absolute_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    record = {"train_file": str(tmp_path / "out" / "a.h5"), "n": 3, "note": "held out by sequence",
              "configs": {"m": {"checkpoint": str(tmp_path / "out" / "m.pt"), "init_from": None}},
              "figures": [str(tmp_path / "out" / "f.png")], "elsewhere": "/no/such/place/b.h5"}
    clean = portable_record(record)
    assert clean == {"train_file": "out/a.h5", "n": 3, "note": "held out by sequence",
                     "configs": {"m": {"checkpoint": "out/m.pt", "init_from": None}},
                     "figures": ["out/f.png"], "elsewhere": "b.h5"}
    command = f"openess reproduce --data {tmp_path / 'out' / 'a.h5'} --out={tmp_path / 'out'} --steps 2"
    assert portable_command(command) == "openess reproduce --data out/a.h5 --out=out --steps 2"
    assert portable_command("openess reproduce --data 'my data.h5'") == shlex.join(
        ["openess", "reproduce", "--data", "my data.h5"])
    assert str(tmp_path) not in json.dumps(clean) and not any(os.path.isabs(w) for w in
                                                             shlex.split(portable_command(command)))


def test_load_or_set_aside(tmp_path):
    def load(p):
        return load_torch_file(p, "checkpoint", "rerun")

    good = tmp_path / "good.pt"
    torch.save({"step": 3}, good)
    assert load_or_set_aside(good, load, "run") == {"step": 3}
    assert load_or_set_aside(tmp_path / "none.pt", load, "run") is None
    bad = damaged_copies(good, tmp_path)["truncated"]
    data = bad.read_bytes()
    with pytest.warns(UserWarning, match=r"truncated\.pt is truncated or corrupt.*Set aside as .*truncated\.pt\.corrupt"):
        assert load_or_set_aside(bad, load, "run") is None
    assert not bad.exists() and bad.with_name("truncated.pt.corrupt").read_bytes() == data   # nothing lost
    torch.save([1, 2], tmp_path / "other.pt")                 # readable but refused by load: left in place
    with pytest.raises(TypeError):
        load_or_set_aside(tmp_path / "other.pt", lambda p: load(p)["step"], "run")
    assert (tmp_path / "other.pt").exists()


def test_atomic_save_renames_whole_or_leaves_the_old_file(tmp_path):
    from openess_lite.safe_io import atomic_save, partial_path
    target = tmp_path / "out" / "x.json"
    with atomic_save(target) as tmp:
        assert tmp == partial_path(target) and str(os.getpid()) in tmp.name   # pid-unique temporary name
        tmp.write_text("first")
        assert not target.exists()                                            # nothing under the real name yet
    assert target.read_text() == "first"
    with pytest.raises(RuntimeError):
        with atomic_save(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "first"                                      # the old file survives
    assert sorted(p.name for p in target.parent.iterdir()) == ["x.json"]      # and no temporary file is left
    with atomic_save(tmp_path / "a.npz", suffix=".npz") as tmp:
        assert tmp.name.endswith(".partial.npz")
        np.savez(tmp, a=np.arange(3))
    assert np.load(tmp_path / "a.npz")["a"].tolist() == [0, 1, 2]
