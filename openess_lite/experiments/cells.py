"""The study's cell store: one JSON file per measured cell, the keys that name them, packs that carry them.

A *cell* is one measurement of the annotation-efficient study (:mod:`~.study`): ``(setting,
initialisation, protocol, seed)``, its key :func:`cell_key` (a schedule-selection run's,
:func:`selection_key`). :class:`CellStore` keeps each measured cell as ``OUT/cells/<key>.json``, written
whole or not at all, so an interrupted study resumes at the next cell; every record carries the
study's *identity* (a hash of what makes its number), and a record of another identity is never
reused. :func:`pack_cells` writes every stored cell into one file that a session can commit, and
:func:`import_cells` takes the cells of such a file (or of an ``efficient.json``) back. The cells'
own clocks give the study's wall and run time (:func:`study_wall_s`, :func:`study_run_s`).
"""
from __future__ import annotations

import json
from pathlib import Path

from ..evaluate import json_safe
from ..safe_io import atomic_save


def cell_key(setting: str, init: str, protocol: str, seed: int) -> str:
    """The key of one cell, ``'<setting>/<init>/<protocol>/s<seed>'`` (its file: ``/`` as ``__``)."""
    return f"{setting}/{init}/{protocol}/s{seed}"


def selection_key(setting: str, init: str, protocol: str, lr: float, seed: int) -> str:
    """The key of one schedule-selection run (a fine-tuning at one learning rate of the grid)."""
    return f"select/{setting}/{init}/{protocol}/lr{lr:g}/s{seed}"


class CellStore:
    """One JSON file per measured cell under ``OUT/cells/`` (written atomically): what makes the
    study resumable. A file whose ``identity`` differs (other sizes or teachers) is ignored."""

    def __init__(self, folder, identity: str):
        self.folder, self.identity = Path(folder), identity
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.folder / (key.replace("/", "__") + ".json")

    def get(self, key: str):
        p = self.path(key)
        if not p.exists():
            return None
        rec = json.loads(p.read_text())
        return rec if rec.get("identity") == self.identity else None

    def put(self, key: str, record: dict) -> dict:
        rec = json_safe({**record, "key": key, "identity": self.identity})
        with atomic_save(self.path(key)) as tmp:
            tmp.write_text(json.dumps(rec, indent=1))
        return rec


def import_cells(paths, store: CellStore, log=print) -> int:
    """Put the cells and schedule-selection runs of earlier results files (``efficient.json``, a
    bundled or committed copy) into ``store`` where their identity is the store's and the store
    lacks them; returns how many it added.

    This carries a study across machines: a session that ends mid-study commits its
    ``efficient.json`` and the next one resumes from it. Checkpoints are not carried, so a pre-training
    that a missing cell needs is trained again (seeded: the same run, up to the CPU's rounding). A
    rounded file (:func:`~.report.rounded`) gives its cells rounded to its digits.
    """
    added = foreign = 0
    for path in paths:
        result = json.loads(Path(path).read_text())
        records = list(result.get("cells") or [])
        for schedule in (result.get("schedules") or {}).values():
            for per_init in (schedule.get("grid") or {}).values():
                records += list(per_init.values())
        for rec in records:
            if rec.get("identity") != store.identity or "key" not in rec:
                foreign += 1        # other teachers, sizes or lengths: never reused
            elif store.get(rec["key"]) is None:
                store.put(rec["key"], {k: v for k, v in rec.items() if k not in ("key", "identity")})
                added += 1
    log(f"imported {added} cells from {len(paths)} file(s); {foreign} of another study's identity ignored")
    return added


PACK_FORMAT = "openess-lite cell pack 1"


def pack_cells(out_dir, path) -> int:
    """Write every cell stored under ``out_dir/cells/`` (schedule-selection runs included, unrounded)
    into one JSON file ``path`` and return how many: what a session commits when it must stop
    mid-study. ``--resume-from path`` (:func:`import_cells`) takes them back in another clone.

    Each record keeps its ``identity``, so a pack may hold several studies' cells and a resumed
    study takes only its own. Raises FileNotFoundError if ``out_dir`` holds no cells."""
    files = sorted((Path(out_dir) / "cells").glob("*.json"))
    if not files:
        raise FileNotFoundError(f"no stored cells under {Path(out_dir) / 'cells'}: nothing to pack")
    records = [json.loads(f.read_text()) for f in files]
    pack = {"format": PACK_FORMAT, "identities": sorted({r.get("identity", "?") for r in records}),
            "cells": records}
    with atomic_save(path) as tmp:
        tmp.write_text(json.dumps(pack, indent=0) + "\n")
    return len(records)


def _timed_runs(records, schedules) -> list:
    """Every fine-tuning run of a study once: its cells and its schedule-selection runs (a cell copied
    from the selection run at the chosen learning rate shares that run's clock and is counted once)."""
    runs = list(records) + [r for s in schedules.values() for by_init in s["grid"].values() for r in by_init.values()]
    seen, distinct = set(), []
    for r in runs:
        clock = (r.get("started_at"), r.get("ended_at"))
        if clock == (None, None) or clock not in seen:
            seen.add(clock)
            distinct.append(r)
    return distinct


def study_wall_s(records, schedules) -> float | None:
    """Wall time of the study by its runs' own clocks: how long at least one run was going, in
    seconds (the union of the runs' [start, end] intervals). Right however the study was run: two
    processes on the same OUT overlap and count once, and the breaks of a study resumed over several
    sessions do not count. A pre-training happens inside the first run that needs it, so it is
    included. None for runs recorded before the clocks were stored."""
    runs = _timed_runs(records, schedules)
    if not runs or any("started_at" not in r or "ended_at" not in r for r in runs):
        return None
    intervals = sorted((r["started_at"], r["ended_at"]) for r in runs)
    busy, (start, end) = 0.0, intervals[0]
    for s, e in intervals[1:]:
        if s > end:                 # a gap (a break, or a process starting): close the busy stretch so far
            busy, (start, end) = busy + end - start, (s, e)
        else:
            end = max(end, e)
    return float(busy + end - start)


def study_run_s(records, schedules) -> float:
    """Seconds of every run summed (cells and selection runs, each once): the study's CPU time in
    core-seconds when each process runs on one thread."""
    return float(sum(r.get("seconds", 0.0) for r in _timed_runs(records, schedules)))


__all__ = ["cell_key", "selection_key", "CellStore", "import_cells", "PACK_FORMAT", "pack_cells", "study_wall_s",
           "study_run_s"]
