"""One toy split shared by the cache, training, protocol, reproduce and widget tests.

Frames of two colour regions split at a random column (red: road, id 5; blue: car, id 8),
labels that follow the split, and random events. :func:`reproduce_on_toy_splits` runs
``openess reproduce`` on them for the tests that check what one option of it records.
"""
import json
import warnings

import numpy as np

from openess_lite import cli
from openess_lite import events as E
from openess_lite import frozen_teachers as FT
from openess_lite.models.frame_encoder import build_frame_encoder
from openess_lite.datasets.samples import SampleWriter

H, W = 32, 48


def make_toy_split(path, n=8, seed=0, *, events_per_sample=400, events_right_only=True,
                   alternate_sequences=False):
    """Write ``n`` toy samples to ``path`` and return it.

    ``events_right_only``: events fall only in the right (car) region, so an event network has
    something to learn; otherwise anywhere. Samples belong to two sequences, by halves
    (``i // (n // 2)``) or alternately (``i % 2``).
    """
    rng = np.random.default_rng(seed)
    with SampleWriter(path, height=H, width=W, dataset="synthetic", class_set="dsec11",
                      sequence_names=["a", "b"]) as wr:
        for i in range(n):
            col = int(rng.integers(W // 4, 3 * W // 4))
            frame = np.zeros((H, W, 3), np.uint8)
            frame[:, :col] = (200, 40, 40)
            frame[:, col:] = (40, 40, 200)
            labels = np.full((H, W), 5, np.uint8)
            labels[:, col:] = 8
            k = events_per_sample
            x0 = col if events_right_only else 0
            ev = E.make_events(rng.integers(x0, W, k), rng.integers(0, H, k), np.sort(rng.integers(0, 10000, k)),
                               rng.choice([-1, 1], k), height=H, width=W)
            wr.add(ev, frame, labels, 10001 + i, sequence=i % 2 if alternate_sequences else i // max(1, n // 2))
    return path


TINY_FRAME_ENCODER = dict(widths=(8, 8, 16, 16), blocks=(1, 1, 1, 1), feat_dim=16, head_width=8)
"""A frame-encoder config small enough for tests (the bundled frame teacher's architecture, narrower)."""


def toy_teachers(height=H, width=W, seed=0):
    """Stand-ins for every teacher role: the two tiny random CLIP towers and a tiny frame encoder."""
    teachers = {role: FT.standin_teacher(name, (height, width)) for role, name in FT.TEACHER_ROLES.items()}
    teachers["frame_ssl"] = FT.FrozenFrameTeacher(build_frame_encoder(TINY_FRAME_ENCODER, seed))
    return teachers


def reproduce_on_toy_splits(toy_splits, tmp_path, monkeypatch, *options):
    """``openess reproduce`` for 2 steps (8 superpixels, one thread) on the toy splits, plus ``options``.

    The teacher cache goes to ``tmp_path/cache`` (``OPENESS_CACHE_DIR``), the results to
    ``tmp_path/results``; warnings (the toy data is far from the paper's) are silenced. Asserts
    the command succeeded.

    Returns
    -------
    out : Path
        The results folder.
    run : dict
        Its ``run.json``.
    """
    monkeypatch.setenv("OPENESS_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "results"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main(["reproduce", "--data", str(toy_splits["train"]), "--test", str(toy_splits["test"]),
                         "--steps", "2", "--superpixels", "8", *options, "--out", str(out), "--no-progress",
                         "--threads", "1"])
    assert code == 0, f"openess reproduce {' '.join(options)} exited with {code}"
    return out, json.loads((out / "run.json").read_text())
