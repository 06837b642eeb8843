"""Sample files and teacher caches at the paper's sizes, written from the fixtures' procedural street.

Shared by ``benchmarks/bench_memory.py``, ``benchmarks/gpu_check.py`` and the paper-preset test:

* :func:`write_samples`: ``n`` samples at DSEC-Semantic's 640x440 (or DDD17's 352x200) in the kit's
  sample layout. Labels and frames come from :func:`openess_lite.datasets.fixtures.street_scene` at
  ``distinct`` scene times, events from its ESIM-style :func:`~openess_lite.datasets.fixtures.simulate_events`
  (the last ``events`` of a 50 ms window, as ESS takes the last N events before a label); sample ``i``
  repeats scene ``i % distinct`` (the file has the paper's size; simulating 2,000 scenes would take long).
* :func:`write_cache`: a complete teacher cache of that file in :mod:`openess_lite.cache`'s layout, with
  *synthetic contents* (no teacher runs: at 640x440 on a CPU the teachers and SLIC would take an hour
  for 2,000 frames): superpixels = a grid of about M blocks, pseudo-labels = the labels, frame features
  and text embeddings random. Shapes and dtypes are the real ones, which is what memory and speed
  depend on. Never use it to measure accuracy.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np

from openess_lite import events as E
from openess_lite.cache import CACHE_FORMAT
from openess_lite.datasets import fixtures
from openess_lite.datasets.labels import DSEC11_TO_DDD17, class_names, map_labels
from openess_lite.datasets.samples import SampleWriter

SIZES = {"dsec": (440, 640, 100_000, "dsec11"), "ddd17": (200, 352, 32_000, "ddd17")}


def scene(k: int, height: int, width: int, events: int, dataset: str, seed: int = 0):
    """``(events, frame, labels, t_end_us)`` of scene ``k``: a 50 ms window ending at its label."""
    t0 = 20_000 * k
    times = np.arange(t0, t0 + 50_001, 5_000, dtype=np.int64)
    v, u = np.mgrid[0:height, 0:width]
    pix, t, p = fixtures.simulate_events(u / width, v / height, times, seed=seed + k)
    pix, t, p = pix[-events:], t[-events:], p[-events:]
    ev = E.make_events(pix % width, pix // width, t - t0, p, height=height, width=width)
    labels19, intensity = fixtures.street_scene(u / width, v / height, times[-1] * 1e-6)
    labels = map_labels(labels19, fixtures.FIXTURE_19_TO_11)
    if dataset == "ddd17":
        labels = map_labels(labels, DSEC11_TO_DDD17)
    return ev, fixtures.render_rgb(labels19, intensity), labels, 50_001


def write_samples(path, n: int, dataset: str = "dsec", *, distinct: int = 8, seed: int = 0) -> Path:
    """Write ``n`` samples of ``dataset``'s paper size to ``path`` (skipped if it already holds them)."""
    height, width, events, class_set = SIZES[dataset]
    path = Path(path)
    if path.exists():
        with h5py.File(path, "r") as f:
            if int(f.attrs.get("num_samples", -1)) == n and int(f.attrs["height"]) == height:
                return path
    scenes = [scene(k, height, width, events, dataset, seed) for k in range(min(n, distinct))]
    settings = json.dumps({"events": events, "fixture": "benchmarks/paper_fixture.py", "distinct": distinct})
    with SampleWriter(path, height=height, width=width, dataset=dataset, class_set=class_set,
                      sequence_names=["fixture_street"], settings=settings) as w:
        for i in range(n):
            ev, frame, labels, t_end = scenes[i % len(scenes)]
            w.add(ev, frame, labels, t_end, sequence=0)
    return path


def write_cache(split_path, cache_path, *, n_superpixels: int = 100, frame_dim: int = 64, frame_stride: int = 8,
                text_dim: int = 512, seed: int = 0) -> Path:
    """A complete teacher cache of ``split_path`` with synthetic contents (see the module docstring)."""
    split_path, cache_path = Path(split_path), Path(cache_path)
    with h5py.File(split_path, "r") as f:
        n, height, width = int(f.attrs["num_samples"]), int(f.attrs["height"]), int(f.attrs["width"])
        class_set = str(f.attrs["class_set"])
        labels = f["labels"]
        prov = {"split": {"name": split_path.name, "num_samples": n}, "indices": None,
                "teachers": "synthetic contents (benchmarks/paper_fixture.py)", "params": {"n_superpixels": n_superpixels}}
        names = class_names(class_set)
        rng = np.random.default_rng(seed)
        side = max(1, int(round(np.sqrt(height * width / n_superpixels))))
        rows, cols = np.mgrid[0:height, 0:width]
        grid = ((rows // side) * (-(-width // side)) + cols // side).astype(np.int16)
        fh, fw = -(-height // frame_stride), -(-width // frame_stride)
        tmp = cache_path.with_name(cache_path.name + ".partial")
        with h5py.File(tmp, "w") as c:
            c.attrs.update(format=CACHE_FORMAT, provenance=json.dumps(prov, sort_keys=True),
                           key=hashlib.sha256(json.dumps(prov, sort_keys=True).encode()).hexdigest(),
                           complete=False, num_samples=n)
            for role in ("maskclip", "dense_teacher"):
                text = rng.standard_normal((len(names), text_dim)).astype(np.float32)
                c.create_dataset(f"text_embeddings/{role}", data=text / np.linalg.norm(text, axis=1, keepdims=True))
                c.create_dataset(f"clip_features/{role}", (n, 1, 1, 1), np.float16)
                c.create_dataset(f"pseudo_labels/{role}", (n, height, width), np.uint8, chunks=(1, height, width),
                                 compression="gzip")
            c["text_embeddings"].attrs["class_names"] = list(names)
            sp = c.create_dataset("superpixels", (n, height, width), np.int16, chunks=(1, height, width),
                                  compression="gzip")
            ff = c.create_dataset("frame_features", (n, frame_dim, fh, fw), np.float16, chunks=(1, frame_dim, fh, fw))
            features = rng.standard_normal((8, frame_dim, fh, fw)).astype(np.float16)
            for i in range(n):
                lab = labels[i]
                pl = np.where(lab == 255, 0, lab).astype(np.uint8)
                for role in ("maskclip", "dense_teacher"):
                    c[f"pseudo_labels/{role}"][i] = pl
                sp[i] = grid
                ff[i] = features[i % len(features)]
            c.attrs["complete"] = True
        tmp.replace(cache_path)
    return cache_path
