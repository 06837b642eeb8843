"""A writer killed mid-write leaves ``<name>.<pid>.partial``; the next writer of the same file removes
it (atomic_save does, so the cache build, the checkpoint writers and the exports all do), and leaves
alone the temporary file of a writer that is still running."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import torch

from openess_lite import cache as C
from openess_lite import train as T
from openess_lite import train_config as TC
from openess_lite.models import EventSegModel, ModelConfig
from openess_lite.safe_io import atomic_save, leftover_partials, remove_dead_partials

from toy_data import make_toy_split, toy_teachers

ROOT = Path(__file__).resolve().parents[1]

WRITER = """
import sys, time
from openess_lite.safe_io import atomic_save
with atomic_save(sys.argv[1]) as tmp:
    tmp.write_bytes(b"half of a large file" * 1000)
    print("writing", flush=True)
    time.sleep(120)
"""


def killed_writer(target: Path) -> Path:
    """Start a process that writes ``target`` through atomic_save, kill -9 it mid-write; its leftover."""
    child = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert child.stdout.readline().strip() == "writing"
    child.send_signal(signal.SIGKILL)
    child.wait()                                     # reaped: its pid runs no more
    leftovers = leftover_partials(target)
    assert [p.name for p in leftovers] == [f"{target.name}.{child.pid}.partial"]
    return leftovers[0]


def dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_a_killed_writers_leftover_is_removed_by_the_next_write(tmp_path):
    target = tmp_path / "cache.h5"
    leftover = killed_writer(target)
    assert not target.exists()
    with atomic_save(target) as tmp:
        assert not leftover.exists()                 # gone before the new write starts
        tmp.write_text("whole")
    assert target.read_text() == "whole" and leftover_partials(target) == []


def test_a_running_writers_partial_is_left_alone(tmp_path):
    target = tmp_path / "run.pt"
    alive = target.with_name(f"{target.name}.{os.getppid()}.partial")    # our parent is running
    dead = target.with_name(f"{target.name}.{dead_pid()}.partial.npz")
    other = tmp_path / "other.pt.1.partial"                             # another file's
    for p in (alive, dead, other):
        p.write_bytes(b"x")
    assert remove_dead_partials(target) == [dead]
    assert alive.exists() and other.exists() and not dead.exists()


def test_the_checkpoint_writer_and_the_cache_build_remove_dead_leftovers(tmp_path):
    ckpt = tmp_path / "run.pt"
    stale = ckpt.with_name(f"{ckpt.name}.{dead_pid()}.partial")
    stale.write_bytes(b"half a checkpoint")
    model = EventSegModel(ModelConfig("frame2voxel", 5, frame_dim=8, text_dim=8, num_classes=3, feat_dim=8, f2e_dim=8))
    T.save_checkpoint(ckpt, model, None, None, 0, [], TC.TrainConfig())
    assert not stale.exists() and torch.load(ckpt, weights_only=True)["step"] == 0

    split = make_toy_split(tmp_path / "toy.h5", n=2, seed=5, events_per_sample=50)
    cache = tmp_path / "toy.cache.h5"
    stale = killed_writer(cache)
    C.build_cache(split, cache, C.CacheParams(n_superpixels=8), teachers=toy_teachers(), progress=False)
    assert not stale.exists() and leftover_partials(cache) == [] and C.read_provenance(cache) is not None
