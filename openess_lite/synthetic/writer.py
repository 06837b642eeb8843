"""Turn synthetic driving sequences into a sample file: events + frame + labels per sample.

A *sample* is what every split of the kit holds (see :mod:`openess_lite.datasets.samples`):
the events of a fixed-duration window that ends at a labelled frame, that frame, its label
map, and here also the true linear intensity and the colour / sub-type attribute maps.

For each sequence (one scene seed) and each of its sample times ``t``:

1. render the scene every ``step_ms`` from ``t - window_ms - warmup_ms`` to ``t``;
2. feed the intensities to :class:`openess_lite.simulate.EventSimulator`; the warm-up part
   lets each pixel's reference level drift away from the first frame (as in a real sensor
   that was already running), and its events are discarded;
3. keep the events with ``t - window_ms <= t_ev < t`` and write them with the frame at ``t``.

``openess synth`` with no options rebuilds the bundled split in ``data/synthetic/``: the same
command gives the same arrays on the same machine (every random draw is seeded).
"""
from __future__ import annotations

import hashlib
import json
import platform
import time
from pathlib import Path

import h5py
import numpy as np
from tqdm.auto import tqdm

from .. import events as E
from ..datasets.labels import DSEC11_NAMES
from ..datasets.samples import SampleFile, SampleWriter
from ..datasets.synthetic_split import location_prior_report
from ..simulate import EventSimulator
from .world import (CANONICAL_HEIGHT, CANONICAL_WIDTH, COLOUR_NAMES, SUBTYPE_NAMES, TEST_SEEDS,
                    TRAIN_SEEDS, make_scene)

# The bundled split. Changing any of these changes the bundled files: regenerate and commit.
BUNDLED_SPLIT = dict(train_sequences=60, test_sequences=20, samples_per_sequence=4, height=CANONICAL_HEIGHT,
               width=CANONICAL_WIDTH, window_ms=50.0, step_ms=2.0, warmup_ms=10.0, contrast_threshold=0.2,
               threshold_sigma=0.03, refractory_us=0, noise_rate_hz=0.05, seed=0)

DEFAULT_OUT = Path(__file__).resolve().parents[2] / "data" / "synthetic"


def _sample_times(duration_s: float, n: int, window_s: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` label times spread over the sequence (one per equal slot, jittered), seconds."""
    t_min = window_s + 0.05
    slots = np.linspace(t_min, duration_s, n + 1)
    return np.sort(slots[:-1] + rng.uniform(0.1, 0.9, n) * np.diff(slots))


def simulate_window(scene, t_label_s: float, *, window_ms: float = 50.0, step_ms: float = 2.0,
                    warmup_ms: float = 10.0, simulator: EventSimulator) -> np.ndarray:
    """Events of ``scene`` in ``[t_label - window, t_label)``, timestamps in µs of the scene clock.

    Parameters
    ----------
    scene : openess_lite.synthetic.world.Scene
    t_label_s : float
        Time of the labelled frame (s); must leave room for the window and warm-up.
    window_ms, step_ms, warmup_ms : float
        Window length, rendering step and discarded warm-up, in milliseconds.
    simulator : EventSimulator
        Sized like the scene; it is reset here (its thresholds and noise stream carry on).

    Returns
    -------
    numpy.ndarray of EVENT_DTYPE, sorted by t, all ``t < t_label`` in µs.
    """
    if step_ms <= 0 or window_ms <= 0 or warmup_ms < 0:
        raise ValueError(f"need step_ms > 0, window_ms > 0, warmup_ms >= 0; got {step_ms}, {window_ms}, {warmup_ms}")
    t_end = int(round(t_label_s * 1e6))
    t_win = t_end - int(round(window_ms * 1e3))
    t_start = t_win - int(round(warmup_ms * 1e3))
    if t_start < 0:
        raise ValueError(f"label time {t_label_s} s leaves no room for a {window_ms} ms window and "
                         f"{warmup_ms} ms warm-up")
    n_steps = int(np.ceil((t_end - t_start) / (step_ms * 1e3)))
    times = np.linspace(t_start, t_end, n_steps + 1).round().astype(np.int64)
    simulator.reset(scene.render(times[0] / 1e6, maps=False)["intensity"], int(times[0]))
    chunks = []
    for t in times[1:]:
        ev = simulator.step(scene.render(t / 1e6, maps=False)["intensity"], int(t))
        if len(ev):
            chunks.append(ev)
    ev = np.concatenate(chunks) if chunks else E.empty()
    return E.slice_time(ev, t_win, t_end).copy()


def make_split(path, seeds, samples_per_sequence: int = 4, *, height: int = CANONICAL_HEIGHT,
               width: int = CANONICAL_WIDTH, window_ms: float = 50.0, step_ms: float = 2.0,
               warmup_ms: float = 10.0, contrast_threshold: float = 0.2, threshold_sigma: float = 0.03,
               refractory_us: int = 0, noise_rate_hz: float = 0.05, seed: int = 0, progress: bool = True,
               desc: str | None = None) -> dict:
    """Write a synthetic sample file with ``len(seeds) * samples_per_sequence`` samples.

    Parameters
    ----------
    path : str or Path
        Output ``.h5`` (written to ``.partial`` first, renamed when complete).
    seeds : sequence of int
        Scene seeds, one sequence each (e.g. ``TRAIN_SEEDS[:60]``).
    samples_per_sequence : int
        Labelled frames per sequence, spread over its duration.
    height, width : int
        Resolution in pixels.
    window_ms, step_ms, warmup_ms : float
        Event window before each label, rendering step, and discarded simulator warm-up.
    contrast_threshold, threshold_sigma, refractory_us, noise_rate_hz
        Passed to :class:`~openess_lite.simulate.EventSimulator`.
    seed : int
        Seeds the sample times and the simulator (scene content comes from ``seeds``).

    Returns
    -------
    dict of statistics: samples, events (total, per-sample mean / min / max), class pixel
    frequencies, generation seconds.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds is empty: give at least one scene seed")
    if samples_per_sequence < 1:
        raise ValueError(f"samples_per_sequence must be >= 1, got {samples_per_sequence}")
    t0 = time.perf_counter()
    counts, class_pixels = [], np.zeros(len(DSEC11_NAMES), np.int64)
    attrs = dict(colour_names=list(COLOUR_NAMES), subtype_names=list(SUBTYPE_NAMES),
                 scene_seeds=seeds, window_ms=window_ms, step_ms=step_ms, warmup_ms=warmup_ms,
                 contrast_threshold=contrast_threshold, threshold_sigma=threshold_sigma,
                 refractory_us=refractory_us, noise_rate_hz=noise_rate_hz, seed=seed,
                 generator="openess_lite.synthetic.writer.make_split")
    with SampleWriter(path, height=height, width=width, dataset="synthetic", class_set="dsec11",
                      sequence_names=[f"scene{s}" for s in seeds], **attrs) as writer:
        bar = tqdm(total=len(seeds) * samples_per_sequence, desc=desc or Path(path).name,
                   disable=not progress, unit="sample")
        for k, scene_seed in enumerate(seeds):
            scene = make_scene(scene_seed, height, width)
            rng = np.random.default_rng([seed, scene_seed])
            sim = EventSimulator(height, width, contrast_threshold, threshold_sigma=threshold_sigma,
                                 refractory_us=refractory_us, noise_rate_hz=noise_rate_hz,
                                 seed=int(rng.integers(2**31)))
            for t_label in _sample_times(scene.duration_s, samples_per_sequence, (window_ms + warmup_ms) / 1e3, rng):
                ev = simulate_window(scene, t_label, window_ms=window_ms, step_ms=step_ms,
                                     warmup_ms=warmup_ms, simulator=sim)
                out = scene.render(t_label)
                writer.add(ev, out["rgb"], out["labels"], int(round(t_label * 1e6)), sequence=k,
                           intensity=out["intensity"], colour=out["colour"], subtype=out["subtype"])
                counts.append(len(ev))
                class_pixels += np.bincount(out["labels"].ravel(), minlength=len(DSEC11_NAMES))[:len(DSEC11_NAMES)]
                bar.update()
        bar.close()
    counts = np.asarray(counts)
    return {"path": str(path), "sequences": len(seeds), "samples": int(len(counts)),
            "events_total": int(counts.sum()), "events_per_sample_mean": float(counts.mean()),
            "events_per_sample_min": int(counts.min()), "events_per_sample_max": int(counts.max()),
            "class_frequency": {n: round(float(c), 5) for n, c in zip(DSEC11_NAMES, class_pixels / class_pixels.sum())},
            "seconds": round(time.perf_counter() - t0, 1)}


def _file_checksum(path) -> str:
    """SHA-256 of the arrays of a sample file (not the HDF5 bytes, which hold timestamps)."""
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                h.update(name.encode())
                h.update(np.ascontiguousarray(obj[()]).tobytes())
        f.visititems(visit)
    return h.hexdigest()


def build(out_dir=None, *, train_sequences: int, test_sequences: int, samples_per_sequence: int,
          height: int, width: int, seed: int = 0, progress: bool = True, command: str = "", **sim) -> dict:
    """Write ``train.h5``, ``test.h5`` and ``manifest.json`` (with the location prior) into ``out_dir``."""
    out_dir = Path(out_dir or DEFAULT_OUT)
    t0 = time.perf_counter()
    splits = {}
    for name, seed_range, n in (("train", TRAIN_SEEDS, train_sequences), ("test", TEST_SEEDS, test_sequences)):
        if n > len(seed_range):
            raise ValueError(f"{name}_sequences must be at most {len(seed_range)}, got {n}")
        splits[name] = make_split(out_dir / f"{name}.h5", seed_range[:n], samples_per_sequence, height=height,
                                  width=width, seed=seed, progress=progress, desc=f"synth {name}", **sim)
        splits[name]["scene_seeds"] = f"{seed_range.start}..{seed_range.start + n - 1}"
    with SampleFile(out_dir / "train.h5") as train, SampleFile(out_dir / "test.h5") as test:
        train_labels, test_labels = train.labels(), test.labels()
    prior = location_prior_report(train_labels, test_labels)
    for name in splits:
        p = out_dir / f"{name}.h5"
        splits[name]["file"] = p.name
        splits[name]["bytes"] = p.stat().st_size
        splits[name]["array_sha256"] = _file_checksum(p)
        del splits[name]["path"]
    manifest = {
        "what": "openess-lite bundled synthetic split: procedural driving scenes, ESIM-style events",
        "command": command or "openess synth",
        "seed": seed, "height": height, "width": width, "samples_per_sequence": samples_per_sequence,
        "simulator": sim, "class_names": list(DSEC11_NAMES),
        "colour_names": list(COLOUR_NAMES), "subtype_names": list(SUBTYPE_NAMES),
        "splits": splits, "location_prior": prior,
        "generation_seconds": round(time.perf_counter() - t0, 1),
        "machine": f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}, "
                   f"numpy {np.__version__}",
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest
