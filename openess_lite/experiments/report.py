"""Tables, figures and files of the annotation-efficient study (the paper's Tables 3 and 4, its
per-class appendix tables and its superpixel figure), from the study's per-seed cells.

Every table and figure of the study is rendered from one results layout; keeping them together
keeps the paper's columns and the kit's side by side (the comparisons of two studies are in :mod:`~openess_lite.experiments.compare`).

:func:`summarize` turns the cells into means ± std and paired differences; :func:`write_efficient`
writes ``table3_annotation_efficient.{md,json}``, ``table4_ablation.{md,json}``,
``per_class.md``, ``superpixels.{md,json}``, ``efficient.json`` and the figures; :func:`merge_studies`
merges studies run in parts; :func:`load_efficient` reads one back. ``docs/build.py`` words the
bundled study for the documents.
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from .. import DATA_DIR
from ..evaluate import fmt_cell, json_safe, paired_difference_interval
from .compare import CONFIDENCE, INIT_LABELS, INITS, cell_mean, column_label, protocol_order
from .paper_tables import PAPER_PER_CLASS_EFFICIENT, PAPER_TABLE3, PAPER_TABLE4

ABLATION_INITS = ("random", "f2e_only", "dense_teacher", "openess")
ABLATION_ROWS = {"random": "Random init.", "f2e_only": "F2E only", "dense_teacher": "T2E only",
                 "openess": "F2E + T2E"}
PAPER_INIT = {"random": "random", "maskclip": "maskclip", "dense_teacher": "dense_teacher", "openess": "openess"}
PAPER_NAMES = {"random": "Random", "maskclip": "MaskCLIP", "dense_teacher": "FC-CLIP", "openess": "OpenESS"}
SETTING_ORDER = ("frame2voxel", "frame2recon", "frame2spike")

PAPER_NOTE = ("The paper's numbers (side tables) are on real DDD17-Seg / DSEC-Semantic with full-size CLIP "
              "models; the kit's are on its synthetic world with tiny teachers and CPU-sized runs: they are "
              "not comparable in absolute terms. Compare orderings and gaps.")

# ---------------------------------------------------------------------------------------------
# From cells to summaries
# ---------------------------------------------------------------------------------------------


def summarize(cells: list, config: dict, schedules: dict, *, class_names) -> dict:
    """The study's result from its per-seed cells.

    Parameters
    ----------
    cells : list of dict
        One per ``(setting, init, protocol, seed)``: ``miou``, ``acc``, ``iou`` (percent) and the
        run's record (``labelled``, ``best_step`` ...).
    config : dict
        ``{part: the configuration that produced it}`` (one entry per part the cells belong to).
    schedules : dict
        ``{protocol: chosen fine-tuning schedule}``.

    Returns
    -------
    dict: ``cells``, ``summary`` (setting -> init -> protocol -> ``miou_mean``, ``miou_std``,
    ``acc_mean``, ``acc_std``, ``iou_mean``, ``miou_seeds``, ``seeds``), ``differences`` (setting ->
    protocol -> ``'openess - X'`` -> :func:`~openess_lite.evaluate.paired_difference_interval`, for
    X every other initialisation measured on the same seeds), ``schedules``, ``config``,
    ``class_names``, ``targets``.
    """
    groups = {}
    for c in cells:
        groups.setdefault((c["setting"], c["init"], c["protocol"]), []).append(c)
    summary = {}
    def order(kv):
        (s, i, p) = kv[0]
        return (SETTING_ORDER.index(s) if s in SETTING_ORDER else len(SETTING_ORDER), s, i, protocol_order(p))

    for (s, i, p), cs in sorted(groups.items(), key=order):
        cs = sorted(cs, key=lambda c: c["seed"])
        miou = [c["miou"] for c in cs]
        iou = np.array([[np.nan if v is None else v for v in c["iou"]] for c in cs], dtype=float)
        summary.setdefault(s, {}).setdefault(i, {})[p] = {
            "miou_mean": float(np.mean(miou)), "miou_std": float(np.std(miou, ddof=1)) if len(cs) > 1 else None,
            "acc_mean": float(np.mean([c["acc"] for c in cs])),
            "acc_std": float(np.std([c["acc"] for c in cs], ddof=1)) if len(cs) > 1 else None,
            "iou_mean": [float(np.mean(col[np.isfinite(col)])) if np.isfinite(col).any() else None for col in iou.T],
            "miou_seeds": miou, "seeds": [c["seed"] for c in cs]}
    differences = {}
    for s, inits in summary.items():
        for p in sorted({p for v in inits.values() for p in v}, key=protocol_order):
            own = (inits.get("openess") or {}).get(p)
            for other, rows in inits.items():
                if other == "openess" or own is None or p not in rows or rows[p]["seeds"] != own["seeds"] \
                        or len(own["seeds"]) < 2:
                    continue
                differences.setdefault(s, {}).setdefault(p, {})[f"openess - {other}"] = paired_difference_interval(
                    own["miou_seeds"], rows[p]["miou_seeds"], CONFIDENCE)
    result = {"cells": list(cells), "summary": summary, "differences": differences, "schedules": schedules,
              "config": config, "class_names": list(class_names)}
    return json_safe(result)


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------


def _mean_std(row: dict | None) -> str:
    if not row:
        return "-"
    if row.get("miou_std") is None:
        return fmt_cell(row["miou_mean"], 1)
    return f"{row['miou_mean']:.1f} ± {row['miou_std']:.1f}"


def _interval(d: dict | None) -> str:
    if not d:
        return "-"
    return f"{d['mean']:+.1f} [{d['low']:+.1f}, {d['high']:+.1f}]"


def _seeds_line(result: dict, setting: str) -> str:
    seeds = sorted({c["seed"] for c in result.get("cells", []) if c["setting"] == setting})
    return (f"mean ± std over {len(seeds)} seed{'s' if len(seeds) != 1 else ''} ({', '.join(map(str, seeds))}); differences are paired by seed, "
            f"with the {CONFIDENCE:.0%} Student-t interval [low, high]")


def part_protocols(result: dict, part: str) -> list:
    """The columns a part of the study was run with: ``['LP', '0.01', ..., 'full']``."""
    cfg = (result.get("config") or {}).get(part) or {}
    full = ["full"] if part == "table3" and cfg.get("full", True) else []
    return ["LP"] + [f"{float(f):g}" for f in cfg.get("budgets") or ()] + full


def table3_markdown(result: dict, setting: str = "frame2voxel") -> str:
    """The paper's Table 3 for one setting: initialisations x LP, budgets, Full (kit: mean ± std),
    the paired differences OpenESS - each initialisation, and the paper's block beside."""
    inits = (result.get("summary") or {}).get(setting, {})
    protocols = [p for p in part_protocols(result, "table3") if any(p in inits.get(i, {}) for i in INITS)]
    cols = [column_label(p) for p in protocols]
    lines = [f"**Kit, {setting}** (synthetic test split, mIoU %; {_seeds_line(result, setting)}; - = not run)", "",
             "| Initialisation | " + " | ".join(cols) + " |", "|" + "---|" * (1 + len(cols))]
    for init in INITS:
        if init in inits:
            lines.append(f"| {INIT_LABELS[init]} | " + " | ".join(_mean_std(inits[init].get(p)) for p in protocols)
                         + " |")
    diffs = (result.get("differences") or {}).get(setting, {})
    for other in ("random", "maskclip", "dense_teacher"):
        if any(f"openess - {other}" in diffs.get(p, {}) for p in protocols):
            lines.append(f"| OpenESS − {INIT_LABELS[other].split(' (')[0]} | " +
                         " | ".join(_interval(diffs.get(p, {}).get(f"openess - {other}")) for p in protocols) + " |")
    paper = PAPER_TABLE3.get(setting)
    if paper:
        pcols = ["LP", "1%", "5%", "10%", "20%", "Full"]
        lines += ["", f"**Paper, {setting}** (real data, mIoU %; FC-CLIP row = the kit's dense teacher)", "",
                  "| Initialisation | " + " | ".join(f"DSEC {c}" for c in pcols) + " | " +
                  " | ".join(f"DDD17 {c}" for c in pcols) + " |", "|" + "---|" * 13]
        for init in INITS:
            r = paper[PAPER_INIT[init]]
            lines.append(f"| {INIT_LABELS[init]} | " + " | ".join(fmt_cell(r["DSEC-Semantic"][c]) for c in pcols) +
                         " | " + " | ".join(fmt_cell(r["DDD17-Seg"][c]) for c in pcols) + " |")
    return "\n".join(lines)


def table4_markdown(result: dict) -> str:
    """The paper's Table 4: F2E / T2E rows x LP and budgets, per setting, the paper's DDD17 beside."""
    summary = result.get("summary") or {}
    blocks = []
    for setting, inits in summary.items():
        if not all(i in inits for i in ("f2e_only", "dense_teacher", "openess")):
            continue
        protocols = [p for p in part_protocols(result, "table4") if any(p in inits.get(i, {}) for i in ABLATION_INITS)]
        cols = [column_label(p) for p in protocols]
        paper = PAPER_TABLE4.get(setting, {})
        lines = [f"**{setting}** ({_seeds_line(result, setting)})", "",
                 "| F2E | T2E | " + " | ".join(f"Kit {c}" for c in cols) + " | " +
                 " | ".join(f"Paper DDD17 {c}" for c in cols) + " |", "|" + "---|" * (2 + 2 * len(cols))]
        for init in ABLATION_INITS:
            row = ABLATION_ROWS[init]
            f2e, t2e = init in ("f2e_only", "openess"), init in ("dense_teacher", "openess")
            lines.append(f"| {'✓' if f2e else ' '} | {'✓' if t2e else ' '} | " +
                         " | ".join(_mean_std(inits.get(init, {}).get(p)) for p in protocols) + " | " +
                         " | ".join(fmt_cell(paper.get(row, {}).get(c)) for c in cols) + " |")
        blocks.append("\n".join(lines))
    blocks.append("T2E only = distilling the dense teacher's pseudo-labels (what OpenESS's own T2E uses). The paper's "
                  "ablation is on DDD17-Seg only.")
    return "\n\n".join(blocks)


def per_class_markdown(result: dict, setting: str, protocol: str) -> str:
    """The paper's per-class appendix table for one setting and protocol: per-class IoU (mean over
    seeds), mIoU and Acc per initialisation, the paper's DSEC rows beside (same 11 classes)."""
    names = result["class_names"]
    inits = (result.get("summary") or {}).get(setting, {})
    lines = [f"**{setting}, {column_label(protocol)}** (IoU %, mean over seeds)", "",
             "| Run | mIoU | " + " | ".join(names) + " | Acc |", "|" + "---|" * (len(names) + 3)]
    for init in INITS:
        r = inits.get(init, {}).get(protocol)
        if r:
            lines.append(f"| Kit {INIT_LABELS[init]} | {fmt_cell(r['miou_mean'])} | " +
                         " | ".join("n/a" if v is None else fmt_cell(v, 1) for v in r["iou_mean"]) +
                         f" | {fmt_cell(r['acc_mean'])} |")
    paper = PAPER_PER_CLASS_EFFICIENT.get(setting, {}).get(column_label(protocol), {})
    for init in INITS:
        r = paper.get(PAPER_INIT[init])
        if r and len(r["iou"]) == len(names):
            lines.append(f"| Paper DSEC {PAPER_NAMES[init]} | {fmt_cell(r['miou'])} | " +
                         " | ".join(fmt_cell(v, 1) for v in r["iou"]) + f" | {fmt_cell(r['acc'])} |")
    return "\n".join(lines)


def superpixel_rows(result: dict) -> dict:
    """``{'SLIC M=25': {protocol: summary row}, ..., 'SAM': ...}`` of the superpixel study."""
    cfg = (result.get("config") or {}).get("superpixels")
    if not cfg:
        return {}
    setting = (cfg.get("settings") or ["frame2voxel"])[0]
    inits = (result.get("summary") or {}).get(setting, {})
    rows = {}
    for m in cfg.get("superpixel_counts") or ():
        init = "openess" if m == 100 else f"openess_M{m}"
        if init in inits:
            rows[f"SLIC M={m}"] = inits[init]
    if "openess_SAM" in inits:
        rows["SAM"] = inits["openess_SAM"]
    return rows


def superpixel_markdown(result: dict) -> str:
    rows = superpixel_rows(result)
    lines = ["OpenESS pre-trained with M superpixels per frame, then linear-probed and fine-tuned with 1 % "
             "labels (as the paper's figure); mIoU (%) on the test split, mean ± std over seeds.", "",
             "| Superpixels | LP | 1% |", "|---|---|---|"]
    for name, r in rows.items():
        lines.append(f"| {name} | {_mean_std(r.get('LP'))} | {_mean_std(r.get('0.01'))} |")
    sam = any(c.get("init") == "openess_SAM" for c in result.get("cells", []))
    lines += ["", "SAM: see the SAM row" if sam else "SAM: not run (no checkpoint given; pass --sam-checkpoint PATH "
              "with segment_anything installed)"]
    return "\n".join(lines)


def schedules_markdown(result: dict) -> str:
    """The fine-tuning schedule chosen per budget on the training split's hold-out."""
    lines = ["| Budget | lr chosen | max steps | hold-out mIoU by lr | best step (mean) | runs still improving at "
             "max steps |", "|---|---|---|---|---|---|"]
    for p, s in sorted((result.get("schedules") or {}).items(), key=lambda kv: protocol_order(kv[0])):
        steps = [c.get("best_step") for c in result.get("cells", []) if c["protocol"] == p and c.get("best_step")]
        grid = ", ".join(f"{k}: {v:.1f}" for k, v in s["holdout_mean_miou"].items()) or s.get("legacy", "-")
        stopped = f"{np.mean(steps):.0f}" if steps else "-"
        runs = [c for c in result.get("cells", []) if c["protocol"] == p and c.get("steps_run")]
        capped = sum(c["best_step"] == c["steps_run"] == s["max_steps"] for c in runs)
        lines.append(f"| {column_label(p)} | {s['lr']:g} | {s['max_steps']} | {grid} | {stopped} | "
                     + (f"{capped} of {len(runs)}" if runs else "-") + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Figures and files
# ---------------------------------------------------------------------------------------------


def plot_budgets(result: dict, setting: str = "frame2voxel", ax=None):
    """mIoU against the label budget (mean ± std over seeds), one line per initialisation; LP dotted."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 3.6))
    inits = (result.get("summary") or {}).get(setting, {})
    for init in INITS:
        rows = {p: r for p, r in inits.get(init, {}).items() if p != "LP"}
        if not rows:
            continue
        ps = sorted(rows, key=protocol_order)
        x = [100.0 if p == "full" else float(p) * 100 for p in ps]
        line = ax.errorbar(x, [rows[p]["miou_mean"] for p in ps], yerr=[rows[p]["miou_std"] or 0 for p in ps],
                           fmt="o-", capsize=2, label=INIT_LABELS[init][:34])[0]
        if "LP" in inits[init]:
            ax.axhline(inits[init]["LP"]["miou_mean"], color=line.get_color(), ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("labelled training samples (%)")
    ax.set_ylabel("test mIoU (%)")
    ax.set_title(f"{setting}: fine-tuning under a label budget (dotted: linear probing)", fontsize=9)
    ax.legend(fontsize=7)
    return ax


def write_efficient(result: dict, out_dir) -> dict:
    """Write the tables (markdown + JSON), ``efficient.json`` and the figures; returns the paths."""
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    paths, summary = {}, result.get("summary") or {}
    t3 = [s for s, inits in summary.items() if "maskclip" in inits]
    if t3:
        md = "# Annotation-efficient ESS (layout of the paper's Table 3)\n\n" + f"*{PAPER_NOTE}*\n\n" + \
             "\n\n".join(table3_markdown(result, s) for s in t3) + \
             "\n\n## Fine-tuning schedules (chosen on the training split's hold-out)\n\n" + schedules_markdown(result) + \
             "\n\nBudget = fraction of the training samples that keep labels (the first samples of each sequence, " \
             "exactly counted: `datasets.splits.budget_mask`).\n"
        paths["table3_md"] = out / "table3_annotation_efficient.md"
        paths["table3_md"].write_text(md)
        paths["table3_json"] = out / "table3_annotation_efficient.json"
        paths["table3_json"].write_text(json.dumps(json_safe({
            "note": PAPER_NOTE, "kit": {s: summary[s] for s in t3},
            "differences": {s: (result.get("differences") or {}).get(s) for s in t3},
            "schedules": result.get("schedules"), "paper_real_data": PAPER_TABLE3}), indent=2))
        pc = []
        for s in t3:
            pc += [per_class_markdown(result, s, p) for p in part_protocols(result, "table3")
                   if any(p in summary[s].get(i, {}) for i in INITS)]
        paths["per_class_md"] = out / "per_class.md"
        paths["per_class_md"].write_text("# Per-class IoU (the paper's appendix tables)\n\n" + f"*{PAPER_NOTE}*\n\n" +
                                         "\n\n".join(pc) + "\n")
        for s in t3:
            fig, ax = plt.subplots(figsize=(5.5, 3.6))
            plot_budgets(result, s, ax)
            fig.tight_layout()
            paths[f"budget_png_{s}"] = out / "figures" / f"miou_vs_budget_{s}.png"
            fig.savefig(paths[f"budget_png_{s}"], dpi=100)
            plt.close(fig)
    t4 = table4_markdown(result)
    if "|" in t4:
        paths["table4_md"] = out / "table4_ablation.md"
        paths["table4_md"].write_text("# F2E / T2E ablation (layout of the paper's Table 4)\n\n" + f"*{PAPER_NOTE}*\n\n"
                                      + t4 + "\n")
        paths["table4_json"] = out / "table4_ablation.json"
        paths["table4_json"].write_text(json.dumps(json_safe({
            "note": PAPER_NOTE, "kit": {s: {ABLATION_ROWS[i]: v.get(i) for i in ABLATION_INITS}
                                        for s, v in summary.items()},
            "paper_real_data": PAPER_TABLE4}), indent=2))
    sp = superpixel_rows(result)
    if sp:
        paths["superpixels_md"] = out / "superpixels.md"
        paths["superpixels_md"].write_text("# Superpixel count (the paper's ablation figure)\n\n" +
                                           superpixel_markdown(result) + "\n")
        paths["superpixels_json"] = out / "superpixels.json"
        paths["superpixels_json"].write_text(json.dumps(json_safe({"kit": sp}), indent=2))
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        for p, label in (("LP", "LP"), ("0.01", "1 % labels")):
            names = [n for n in sp if p in sp[n]]
            ax.errorbar(range(len(names)), [sp[n][p]["miou_mean"] for n in names],
                        yerr=[sp[n][p]["miou_std"] or 0 for n in names], fmt="o-", capsize=2, label=label)
        ax.set_xticks(range(len(sp)), [n.replace("SLIC ", "") for n in sp], fontsize=8)
        ax.set_ylabel("test mIoU (%)")
        ax.set_title("OpenESS pre-training vs superpixel count", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths["superpixels_png"] = out / "figures" / "superpixels.png"
        fig.savefig(paths["superpixels_png"], dpi=100)
        plt.close(fig)
    paths["json"] = out / "efficient.json"
    # compact: the bundled copy of this file counts against data/synthetic/'s 60 MiB
    paths["json"].write_text(json.dumps(json_safe(result), separators=(",", ":")))
    return paths


def rounded(obj, digits: int = 4):
    """``obj`` with every float rounded to ``digits`` decimals (recursively): the cells are stored so,
    and the summary is computed from the rounded cells, so the file agrees with itself.

    A non-zero float that would round to 0 keeps ``digits`` significant figures instead: the official
    learning rate 1e-5 must not be stored as 0."""
    if isinstance(obj, float):
        short = round(obj, digits)
        return short if short != 0 or obj == 0 else float(f"{obj:.{digits}g}")
    if isinstance(obj, dict):
        return {k: rounded(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [rounded(v, digits) for v in obj]
    return obj


def merge_studies(paths, out_dir) -> dict:
    """Merge the ``efficient.json`` of several studies (e.g. parts run one after the other or on
    two machines) into one and write its tables into ``out_dir``.

    The cells are united (a cell measured twice must agree on its identity: same sizes and
    teachers; ``ValueError`` otherwise); ``config`` keeps every part's own configuration, so the
    merged file describes each part it holds; schedules must agree.
    """
    studies = [load_efficient(p) for p in paths]
    if not studies:
        raise ValueError("no study to merge")
    cells, config, schedules = {}, {}, {}
    for p, s in zip(paths, studies):
        for part, c in s["config"].items():
            if part in config and config[part].get("identity") != c.get("identity"):
                raise ValueError(f"{p}: part {part!r} was run with other sizes or teachers than in an earlier file; "
                                 "cannot merge")
            config[part] = {**c, "source": str(p)}
        for k, v in (s.get("schedules") or {}).items():
            if k in schedules and schedules[k]["lr"] != v["lr"]:
                raise ValueError(f"{p}: schedule {k} differs from an earlier file's; cannot merge")
            schedules[k] = v
        for c in s["cells"]:
            key = (c["setting"], c["init"], c["protocol"], c["seed"])
            if key in cells and cells[key].get("identity") != c.get("identity"):
                raise ValueError(f"{p}: cell {key} was measured with other sizes or teachers; cannot merge")
            cells[key] = c
    merged = summarize(list(cells.values()), config, schedules, class_names=studies[0]["class_names"])
    merged["merged_from"] = [str(p) for p in paths]
    merged["timings_s"] = {str(p): s.get("timings_s") for p, s in zip(paths, studies)}
    write_efficient(merged, out_dir)
    return merged


def load_efficient(path) -> dict:
    """Read a study's ``efficient.json`` (``FileNotFoundError`` if absent)."""
    path = Path(path)
    if path.is_dir():
        path = path / "efficient.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found; make it with `openess efficient-study`")
    result = json.loads(path.read_text())
    return result if "cells" in result else from_legacy(result)


ANNOTATION_EFFICIENT_DIR = DATA_DIR.parent / "annotation_efficient"
"""Where the bundled annotation-efficient study and its ablations are kept (``data/annotation_efficient/``):
records the kit quotes but never loads to run, so they stay out of ``data/synthetic/``'s 60-MiB budget."""
BUNDLED_STUDY = ANNOTATION_EFFICIENT_DIR / "efficient_results.json"
"""The bundled study (3 seeds, ``--epoch-scale 1.0``) that notebook 08 and ``docs/`` quote."""


LEGACY_ROWS = {"Random init.": "random", "F2E only": "f2e_only", "T2E only": "dense_teacher", "F2E + T2E": "openess"}


def from_legacy(old: dict) -> dict:
    """A study file of the old format (one seed, fixed 40-step fine-tuning, four runs merged with
    only the first run's config) as cells, summarised like a new one. Every part gets the shared
    sizes (the old merge checked they agreed) and a ``legacy`` note; what each part ran is read
    from what it holds."""
    cfg, seed = old["config"], old["config"].get("seed", 0)
    main = old.get("setting", "frame2voxel")
    cells = []

    def add(setting, init, protocol, m):
        cells.append({**m, "setting": setting, "init": init, "protocol": protocol, "seed": seed})

    for init, m in (old.get("linear_probe") or {}).items():
        add(main, init, "LP", m)
    for setting, rows in (old.get("ablation") or {}).items():
        for row, m in rows.items():
            if not (setting == main and LEGACY_ROWS[row] in (old.get("linear_probe") or {})):
                add(setting, LEGACY_ROWS[row], "LP", m)
    for init, rows in (old.get("budgets") or {}).items():
        for f, m in rows.items():
            add(main, init, f, m)
    for init, m in (old.get("full") or {}).items():
        add(main, init, "full", m)
    counts = []
    for name, m in (old.get("superpixels") or {}).items():
        if name.startswith("SLIC M="):
            counts.append(int(name.split("=")[1]))
            if counts[-1] != 100:
                add(main, f"openess_M{counts[-1]}", "LP", m)
    note = ("converted on load from the old one-seed format: fine-tuning ran a fixed "
            f"{cfg.get('finetune_steps')} steps at lr 2e-3 with no hold-out; the superpixel study was linear-probed only; "
            f"merged from {len(old.get('merged_from') or [1])} runs sharing these sizes")
    shared = {k: cfg.get(k) for k in ("pretrain_steps", "finetune_steps", "probe_steps", "probe_pixels",
                                      "train_sequences", "test_sequences", "train_overrides")}
    settings = [main] + [s for s in (old.get("ablation") or {}) if s != main]
    config = {"table3": {**shared, "settings": [main], "table3_settings": [main], "seeds": [seed],
                         "budgets": sorted({float(f) for r in (old.get("budgets") or {}).values() for f in r}),
                         "inits": list(old.get("budgets") or {}), "full": bool(old.get("full")), "legacy": note},
              "table4": {**shared, "settings": settings, "seeds": [seed], "budgets": [], "legacy": note},
              "superpixels": {**shared, "settings": [main], "seeds": [seed], "superpixel_counts": counts,
                              "legacy": note}}
    schedules = {f: {"lr": 2e-3, "max_steps": cfg.get("finetune_steps"), "holdout_mean_miou": {},
                     "legacy": "fixed steps, no hold-out (old format)"}
                 for f in sorted({c["protocol"] for c in cells if c["protocol"] != "LP"}, key=protocol_order)}
    result = summarize(cells, config, schedules, class_names=old["class_names"])
    result.update(legacy=True, teachers=old.get("teachers"), timings_s=old.get("timings_s"),
                  merged_from=old.get("merged_from"), num_train=old.get("num_train"), num_test=old.get("num_test"))
    return result


__all__ = ["rounded", "INITS", "ABLATION_INITS", "INIT_LABELS", "ABLATION_ROWS", "PAPER_NOTE", "CONFIDENCE", "column_label",
           "summarize", "cell_mean", "table3_markdown", "table4_markdown", "per_class_markdown",
           "part_protocols", "superpixel_rows", "superpixel_markdown", "schedules_markdown", "plot_budgets",
           "write_efficient", "merge_studies", "load_efficient", "from_legacy", "ANNOTATION_EFFICIENT_DIR",
           "BUNDLED_STUDY"]
