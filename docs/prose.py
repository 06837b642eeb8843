"""The sentences and tables README.md and ``docs/`` quote, written from the kit's bundled result files.

Not part of the library: the library computes results and writes result files; this module words
them for the documents, and holds the kit's acceptance targets (what a result was hoped to reach).
``docs/build.py`` puts each text between its markers; ``tests/test_docs_blocks.py`` fails when a
committed block differs from what these functions write.
"""
from __future__ import annotations

from openess_lite import evaluate as ev
from openess_lite.experiments.annotation_free import TEACHER_ROWS, fmt_mean_std, result_methods
from openess_lite.experiments.report import INITS, cell_mean, column_label, still_improving

# --------------------------------------------------------------------------- the annotation-free run


def results_table(summary: dict, teacher_rows: dict | None = None) -> str:
    """The markdown table of a bundled annotation-free run (``summary.json``): mean ± std per method
    over the seeds, the teachers' own frame pseudo-labels (``teacher_rows``, ``run.json``'s
    ``teacher_frame_pseudo_labels``: one number each, no seed), then OpenESS minus each baseline with
    its paired 95 % interval."""
    n = len(summary["seeds"])
    lines = [f"| Method (zero-shot, test split, {n} seeds) | mIoU mean ± std | Acc mean ± std |", "|---|---|---|"]
    for m in result_methods(summary):
        r = summary[m]
        lines.append(f"| {m} | {fmt_mean_std(r['miou'], r['miou_std'])} | {fmt_mean_std(r['acc'], r['acc_std'])} |")
    for name, r in (teacher_rows or {}).items():
        lines.append(f"| *{name}* | {ev.fmt_cell(r['miou'])} | {ev.fmt_cell(r['acc'])} |")
    for name, d in summary["paired_differences"].items():
        lines.append(f"| {name.replace('-', ' − ', 1)} (paired, 95 % interval) | {d['mean']:+.2f} "
                     f"[{d['low']:+.2f}, {d['high']:+.2f}] | |")
    return "\n".join(lines)


ANNOTATION_FREE_TARGETS = {"openess_minus_dense_teacher": 2.0, "openess_minus_maskclip": 10.0,
                           "openess_minus_own_teacher_frames": 5.0}
"""The kit's annotation-free targets (mIoU points): OpenESS minus the dense-teacher baseline (with the
paired interval above 0 too), minus the MaskCLIP baseline, minus its own teacher's frame pseudo-labels."""


def annotation_free_targets(summary: dict, run: dict, frame_study: dict | None = None) -> dict:
    """Each annotation-free target of a bundled run, from its files: ``{name: {'met', 'value', ...}}``.

    ``summary`` / ``run``: ``summary.json`` / ``run.json``; ``frame_study``: ``frame_teachers.json``
    (adds F2E with the self-supervised frame teacher >= F2E with the dense CLIP teacher, paired by seed).
    """
    targets = ANNOTATION_FREE_TARGETS
    d, out = summary["paired_differences"], {}
    if "openess-dense_teacher" in d:
        x = d["openess-dense_teacher"]
        out["openess_minus_dense_teacher"] = {"met": bool(x["mean"] >= targets["openess_minus_dense_teacher"]
                                                          and x["low"] > 0), "value": x["mean"],
                                              "low": x["low"], "high": x["high"],
                                              "target": targets["openess_minus_dense_teacher"]}
    if "openess-maskclip" in d:
        x = d["openess-maskclip"]
        out["openess_minus_maskclip"] = {"met": bool(x["mean"] >= targets["openess_minus_maskclip"]), "value": x["mean"],
                                         "low": x["low"], "high": x["high"], "target": targets["openess_minus_maskclip"]}
    own = run["configs"]["openess"]["pseudo_labels"]
    teacher = run["teacher_frame_pseudo_labels"][TEACHER_ROWS[own]]["miou"]
    gap = summary["openess"]["miou"] - teacher
    out["openess_minus_own_teacher_frames"] = {"met": bool(gap >= targets["openess_minus_own_teacher_frames"]),
                                               "value": gap, "teacher": own, "teacher_miou": teacher,
                                               "openess_miou": summary["openess"]["miou"],
                                               "target": targets["openess_minus_own_teacher_frames"]}
    if frame_study is not None and "dense" in frame_study["frame_teachers"]:
        ref = frame_study["reference"]
        x = frame_study["frame_teachers"]["dense"]["differences"][f"openess({ref})-openess(dense)"]
        out["f2e_ssl_ge_f2e_dense"] = {"met": bool(x["mean"] >= 0), "value": x["mean"], "low": x["low"],
                                       "high": x["high"], "target": 0.0}
    return out


def targets_sentence(targets: dict) -> str:
    """One paragraph on :func:`annotation_free_targets`: each target, its measurement, met or not."""
    words = {"openess_minus_dense_teacher": "OpenESS − dense-teacher baseline",
             "openess_minus_maskclip": "OpenESS − MaskCLIP baseline",
             "openess_minus_own_teacher_frames": "OpenESS − its own teacher's frame pseudo-labels",
             "f2e_ssl_ge_f2e_dense": "OpenESS with the self-supervised frame teacher − with the dense CLIP teacher"}
    parts = []
    for name, t in targets.items():
        interval = f" [{t['low']:+.2f}, {t['high']:+.2f}]" if "low" in t else ""
        need = f"≥ {t['target']:+.1f}" + (" with the interval above 0" if name == "openess_minus_dense_teacher" else "")
        parts.append(f"{words[name]}: {t['value']:+.2f}{interval} (target {need}: {'met' if t['met'] else 'not met'})")
    met = sum(t["met"] for t in targets.values())
    return f"Targets met: {met} of {len(targets)}. " + "; ".join(parts) + "."


ONE_SEED_TARGET_MIN = 15.0
"""The kit's target for the default one-seed ``openess reproduce`` (minutes)."""


def one_seed_minutes(run: dict) -> float:
    """What a one-seed run of a bundled run's job costs (minutes): the cache, then its first seed."""
    t, seeds = run["timings_s"], run["seeds"]
    per_seed = sum(v for k, v in t.items() if k.endswith(f"_seed{seeds[0]}_s"))
    return (t["cache_s"] + t["encode_s"] + per_seed) / 60


def timing_sentence(run: dict) -> str:
    """A bundled run's ``timings_s`` in words: the teacher cache, each seed's training, what a one-seed
    run of the same job costs, and how that stands against the kit's one-seed target."""
    t, seeds = run["timings_s"], run["seeds"]
    per_seed = [sum(v for k, v in t.items() if k.endswith(f"_seed{s}_s")) for s in seeds]
    one_seed = t["cache_s"] + t["encode_s"] + per_seed[0]
    text = (f"Its timings (`run.json`): the teacher cache {t['cache_s']:.0f} s, then "
            + ", ".join(f"{x / 60:.1f}" for x in per_seed) + f" min for the {len(run['methods'])} methods of seeds "
            + ", ".join(map(str, seeds)) + f"; {t['total_s'] / 60:.1f} min in all. A one-seed run of the same job "
            f"(the cache, then seed {seeds[0]}) is {one_seed / 60:.1f} min.")
    over = one_seed / 60 - ONE_SEED_TARGET_MIN
    largest = "the largest" if t["cache_s"] > per_seed[0] else "a"
    verdict = (f"misses the {ONE_SEED_TARGET_MIN:.0f}-minute target there, by {over:.1f} min" if over > 0 else
               f"meets the {ONE_SEED_TARGET_MIN:.0f}-minute target there, with {-over:.1f} min to spare")
    return (text + f" So the default one-seed `openess reproduce` {verdict}; the first build of its teacher cache "
            f"is {largest} part of it.")


# --------------------------------------------------------------------------- the annotation-efficient study


def _flat_timings(t) -> dict:
    """``timings_s`` of one run, or of merged runs (one dict per run), flattened."""
    out = {}
    for k, v in (t or {}).items():
        if isinstance(v, dict):
            out.update({f"{kk} ({k})": vv for kk, vv in v.items()})
        elif isinstance(v, (int, float)):
            out[k] = v
    return out


def _target_words(key: str, t: dict) -> str:
    """A target check in a few words with its measured numbers."""
    nums = ", ".join(f"{k} {v:.1f}" for k, v in t.items() if isinstance(v, float))
    return f"{key.replace('_', ' ')}: {nums}"


def efficient_sentence(result: dict) -> str:
    """A study file in one paragraph: OpenESS minus random at LP and 1 %, Full against LP, the targets
    missed (the file's ``targets``), the still-improving runs and the times."""
    cfg = next(iter(result["config"].values()))
    setting = cfg["settings"][0]
    n = len(cfg["seeds"])
    diffs = (result.get("differences") or {}).get(setting, {})
    parts = []
    for p in ("LP", "0.01"):
        d = diffs.get(p, {}).get("openess - random")
        own, rnd = cell_mean(result, setting, "openess", p), cell_mean(result, setting, "random", p)
        if d:
            parts.append(f"{d['mean']:+.1f} mIoU at {column_label(p)} (95 % interval {d['low']:+.1f} to {d['high']:+.1f})")
        elif own is not None and rnd is not None:
            parts.append(f"{own - rnd:+.1f} mIoU at {column_label(p)} (one seed: no interval)")
    full = {i: cell_mean(result, setting, i, "full") for i in INITS}
    lp = {i: cell_mean(result, setting, i, "LP") for i in INITS}
    above = [i for i in INITS if full[i] is not None and lp[i] is not None and full[i] > lp[i]]
    text = (f"In the bundled study ({setting}, {n} seed{'s' if n != 1 else ''}, {len(result['cells'])} cells), "
            "OpenESS pre-training minus random initialisation is " + " and ".join(parts) + "; full supervision "
            f"scores above linear probing for {len(above)} of {sum(v is not None for v in full.values())} "
            "initialisations.")
    short = [k for k, t in (result.get("targets") or {}).items() if not t["met"]]
    if short:
        text += f" Short of the kit's targets: {len(short)} of {len(result['targets'])} checks (" + \
            "; ".join(_target_words(k, result["targets"][k]) for k in short) + ")."
    rising, runs = still_improving(result)
    if runs:
        text += (f" {rising} of {runs} fine-tuning runs scored their best hold-out mIoU at their last evaluation "
                 "(still improving when the schedule ended).")
    timings = _flat_timings(result.get("timings_s"))
    # the runs' own clocks (wall_s: how long some run was going) where the file has them: a study split
    # between two processes or resumed after a break is then timed right; older files have only total_s
    key = "wall_s" if any(k.startswith("wall_s") and v for k, v in timings.items()) else "total_s"
    wall = sum(v for k, v in timings.items() if k.startswith(key) and v)
    if wall:
        text += f" It took {wall / 60:.0f} min of wall time in all (`timings_s`)."
    cpu = sum(v for k, v in timings.items() if k.startswith("runs_s") and v)
    if cpu:     # each process runs on one thread: the runs' seconds added are core-seconds
        text += f" Its runs took {cpu / 3600:.1f} CPU-hours."
    return text


def schedule_sentence(cmp: dict) -> str:
    """:func:`openess_lite.experiments.report.schedule_comparison` of two studies in one paragraph."""
    s, l = cmp["epoch_scale"]["short"], cmp["epoch_scale"]["long"]
    fl = "; ".join(f"{i} {v['long']:+.1f} (was {v['short']:+.1f})" for i, v in cmp["full_minus_lp"].items())
    text = (f"At `--epoch-scale {l:g}` ({cmp['setting']}, {', '.join(column_label(p) for p in cmp['protocols'])}; "
            f"\"was\": the same cells at {s:g}), Full minus LP is {fl} mIoU")
    for p, d in cmp["openess_minus_random"].items():
        if d["long"] and d["short"]:
            text += (f"; OpenESS minus random at {column_label(p)} is {d['long']['mean']:+.1f} "
                     f"[{d['long']['low']:+.1f}, {d['long']['high']:+.1f}] (was {d['short']['mean']:+.1f} "
                     f"[{d['short']['low']:+.1f}, {d['short']['high']:+.1f}])")
    (r_l, n_l), (r_s, n_s) = cmp["still_improving"]["long"], cmp["still_improving"]["short"]
    lrs = ", ".join(f"{column_label(p)} {v['long']:g} (was {v['short']:g})" for p, v in cmp["lr"].items())
    return (text + f". {r_l} of {n_l} of these fine-tuning runs scored their best hold-out mIoU at their last "
            f"evaluation (was {r_s} of {n_s}); the hold-out chose learning rates {lrs}.")
