"""Tables, figures and files of the annotation-efficient study (the paper's Tables 3 and 4).

:func:`write_efficient` writes ``table3_annotation_efficient.{md,json}``, ``table4_ablation.{md,json}``,
``superpixels.{md,json}``, ``efficient.json`` and the figures; :func:`merge_studies` merges runs made
in parts; :func:`load_efficient` reads a previous run back.
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt

from ..evaluate import fmt_cell, json_safe
from ..models import SETTINGS

INITS = ("random", "maskclip", "dense_teacher", "openess")
INIT_LABELS = {"random": "Random init.", "maskclip": "MaskCLIP pseudo-labels (distilled)",
               "dense_teacher": "Dense-teacher pseudo-labels (distilled; stand-in for FC-CLIP)",
               "openess": "OpenESS (F2E + T2E)"}

# The paper's real-data numbers for display beside the kit's, in the same style as
# evaluate.PAPER_TABLE1_ANNOTATION_FREE. !!! MUST BE FILLED IN FROM THE PAPER (Kong et al., CVPR
# 2024, Tables 3 and 4): they were not available offline when this was written, so every value is
# None (printed "?"). Never guess them.
PAPER_TABLE3 = {init: {ds: {col: None for col in ("LP", "1%", "5%", "10%", "20%", "Full")}
                       for ds in ("DDD17-Seg", "DSEC-Semantic")} for init in INITS}

PAPER_TABLE4 = {row: {s: None for s in SETTINGS} for row in ("F2E only", "T2E only", "F2E + T2E")}

PAPER_NOTE = ("Paper numbers are on real DDD17-Seg / DSEC-Semantic with full-size CLIP models; the "
              "kit's are on its synthetic world with tiny teachers and CPU-sized runs. Compare "
              "orderings, not absolute values. \"?\" = paper value not yet filled in "
              "(openess_lite.experiments.report.PAPER_TABLE3 / PAPER_TABLE4).")


def check_targets(result: dict) -> dict:
    """The issue's targets on the measured numbers: LP gap >= 15, 1 % gap >= 5, F2E+T2E >= each alone."""
    out = {}
    lp = result.get("linear_probe") or {}
    if "openess" in lp and "random" in lp:
        gap = lp["openess"]["miou"] - lp["random"]["miou"]
        out["lp_pretrain_minus_random"] = {"value": gap, "target": 15.0, "met": bool(gap >= 15.0)}
    b = result.get("budgets") or {}
    if "openess" in b and "random" in b and "0.01" in b["openess"]:
        gap = b["openess"]["0.01"]["miou"] - b["random"]["0.01"]["miou"]
        out["budget1_pretrain_minus_random"] = {"value": gap, "target": 5.0, "met": bool(gap >= 5.0)}
    for setting, rows in (result.get("ablation") or {}).items():
        both = rows["F2E + T2E"]["miou"]
        out[f"ablation_{setting}"] = {"both": both, "f2e_only": rows["F2E only"]["miou"],
                                      "t2e_only": rows["T2E only"]["miou"],
                                      "met": bool(both >= rows["F2E only"]["miou"] and both >= rows["T2E only"]["miou"])}
    return out


def table3_markdown(result: dict, dataset: str = "synthetic") -> str:
    """The paper's Table 3 layout: one row per initialisation, LP and the budgets as columns."""
    budgets = result.get("budgets") or {}
    fractions = sorted({f for rows in budgets.values() for f in rows}, key=float)
    cols = ["LP"] + [f"{float(f) * 100:g}%" for f in fractions] + ["Full"]
    head = "| Initialisation | " + " | ".join(f"Kit {c}" for c in cols) + " | " + \
           " | ".join(f"Paper DSEC {c}" for c in cols) + " |"
    lines = [f"Kit: {dataset}, {result['setting']}, mIoU (%) on the test split; - = not run.", "", head,
             "|" + "---|" * (1 + 2 * len(cols))]
    lp = result.get("linear_probe") or {}
    for init in INITS:
        if init not in budgets and init not in lp:
            continue
        kit = [lp.get(init, {}).get("miou", "-")] + \
              [budgets.get(init, {}).get(f, {}).get("miou", "-") for f in fractions] + \
              [(result.get("full") or {}).get(init, {}).get("miou", "-")]
        paper = PAPER_TABLE3[init]["DSEC-Semantic"]
        lines.append(f"| {INIT_LABELS[init]} | " + " | ".join(fmt_cell(v) for v in kit) + " | " +
                     " | ".join(fmt_cell(paper.get(c)) for c in cols) + " |")
    lines += ["", f"*{PAPER_NOTE}*", "Budget = fraction of the training samples that keep labels (the first "
              "samples of each sequence, exactly counted: see `datasets.splits.budget_mask`)."]
    return "\n".join(lines)


def table4_markdown(result: dict) -> str:
    """The paper's Table 4 layout: F2E / T2E check marks, linear-probing mIoU per representation."""
    settings = list(result["ablation"])
    lines = ["Linear-probing mIoU (%) on the test split.", "",
             "| F2E | T2E | " + " | ".join(f"Kit {s}" for s in settings) + " | " +
             " | ".join(f"Paper {s}" for s in settings) + " |", "|" + "---|" * (2 + 2 * len(settings))]
    for row, (f2e, t2e) in (("Random init.", (False, False)), ("F2E only", (True, False)),
                            ("T2E only", (False, True)), ("F2E + T2E", (True, True))):
        paper = PAPER_TABLE4.get(row, {})
        lines.append(f"| {'✓' if f2e else ' '} | {'✓' if t2e else ' '} | " +
                     " | ".join(fmt_cell(result["ablation"][s][row]["miou"]) for s in settings) + " | " +
                     " | ".join(fmt_cell(paper.get(s)) if row in PAPER_TABLE4 else "-" for s in settings) + " |")
    lines += ["", f"*{PAPER_NOTE}*", "T2E only = distilling the dense teacher's pseudo-labels (the pseudo-labels "
              "OpenESS's own T2E uses)."]
    return "\n".join(lines)


def per_class_markdown(rows: dict, class_names) -> str:
    """Per-class IoU (percent) of several named results."""
    lines = ["| Run | mIoU | " + " | ".join(class_names) + " |", "|" + "---|" * (len(class_names) + 2)]
    for name, m in rows.items():
        lines.append(f"| {name} | {fmt_cell(m['miou'])} | " + " | ".join(fmt_cell(v, 1) for v in m["iou"]) + " |")
    return "\n".join(lines)


def superpixel_markdown(result: dict) -> str:
    lines = ["OpenESS pre-training with M superpixels per frame; linear-probing mIoU (%) on the test split.", "",
             "| Superpixels | LP mIoU | LP Acc |", "|---|---|---|"]
    for name, m in result["superpixels"].items():
        lines.append(f"| {name} | {fmt_cell(m['miou'])} | {fmt_cell(m['acc'])} |")
    lines += ["", result.get("superpixel_note", "")]
    return "\n".join(lines)


def plot_budgets(result: dict, ax=None):
    """mIoU against the label budget, one line per initialisation (LP as a dashed level)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 3.6))
    for j, init in enumerate(INITS):
        if init not in (result.get("budgets") or {}):
            continue
        full = (result.get("full") or {}).get(init)
        fr = [float(f) * 100 for f in result["budgets"][init]] + ([100.0] if full else [])
        miou = [r["miou"] for r in result["budgets"][init].values()] + ([full["miou"]] if full else [])
        line, = ax.plot(fr, miou, "o-", label=INIT_LABELS[init][:34])
        if init in (result.get("linear_probe") or {}):
            ax.axhline(result["linear_probe"][init]["miou"], color=line.get_color(), ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("labelled training samples (%)")
    ax.set_ylabel("test mIoU (%)")
    ax.set_title("fine-tuning under a label budget (dotted: linear probing)", fontsize=9)
    ax.legend(fontsize=7)
    return ax


def write_efficient(result: dict, out_dir) -> dict:
    """Write the tables (markdown + JSON), ``efficient.json`` and the figures; returns the paths."""
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    paths = {}
    names = result["class_names"]
    if result.get("budgets") or result.get("linear_probe"):
        rows = {f"LP {INIT_LABELS[i]}": m for i, m in (result.get("linear_probe") or {}).items()}
        rows.update({f"{float(f) * 100:g}% {INIT_LABELS[i]}": r for i, rs in (result.get("budgets") or {}).items()
                     for f, r in rs.items() if f == min(rs, key=float)})
        md = ("# Annotation-efficient ESS (layout of the paper's Table 3)\n\n" + table3_markdown(result) +
              "\n\n## Per-class IoU (%)\n\n" + per_class_markdown(rows, names) + "\n")
        paths["table3_md"] = out / "table3_annotation_efficient.md"
        paths["table3_md"].write_text(md)
        paths["table3_json"] = out / "table3_annotation_efficient.json"
        paths["table3_json"].write_text(json.dumps(json_safe({
            "note": PAPER_NOTE, "setting": result["setting"], "class_names": names,
            "kit": {"linear_probe": result.get("linear_probe"), "budgets": result.get("budgets"),
                    "full": result.get("full")},
            "paper_real_data": PAPER_TABLE3}), indent=2))
        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        plot_budgets(result, ax)
        fig.tight_layout()
        paths["budget_png"] = out / "figures" / "miou_vs_budget.png"
        fig.savefig(paths["budget_png"], dpi=100)
        plt.close(fig)
    if result.get("ablation"):
        rows = {f"{s} {r}": m for s, rs in result["ablation"].items() for r, m in rs.items()}
        paths["table4_md"] = out / "table4_ablation.md"
        paths["table4_md"].write_text("# F2E / T2E ablation (layout of the paper's Table 4)\n\n" +
                                      table4_markdown(result) + "\n\n## Per-class IoU (%)\n\n" +
                                      per_class_markdown(rows, names) + "\n")
        paths["table4_json"] = out / "table4_ablation.json"
        paths["table4_json"].write_text(json.dumps(json_safe({
            "note": PAPER_NOTE, "class_names": names, "kit_linear_probe": result["ablation"],
            "paper_real_data": PAPER_TABLE4}), indent=2))
    if result.get("superpixels"):
        paths["superpixels_md"] = out / "superpixels.md"
        paths["superpixels_md"].write_text("# Superpixel count (the paper's ablation figure)\n\n" +
                                           superpixel_markdown(result) + "\n")
        paths["superpixels_json"] = out / "superpixels.json"
        paths["superpixels_json"].write_text(json.dumps(json_safe(
            {"note": result.get("superpixel_note"), "kit_linear_probe": result["superpixels"]}), indent=2))
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        names_sp = list(result["superpixels"])
        ax.plot(range(len(names_sp)), [result["superpixels"][n]["miou"] for n in names_sp], "o-")
        ax.set_xticks(range(len(names_sp)), [n.replace("SLIC ", "") for n in names_sp], fontsize=8)
        ax.set_ylabel("LP mIoU (%)")
        ax.set_title("OpenESS pre-training vs superpixel count", fontsize=9)
        fig.tight_layout()
        paths["superpixels_png"] = out / "figures" / "superpixels.png"
        fig.savefig(paths["superpixels_png"], dpi=100)
        plt.close(fig)
    paths["json"] = out / "efficient.json"
    paths["json"].write_text(json.dumps(json_safe(result), indent=2))
    return paths


def merge_studies(paths, out_dir) -> dict:
    """Merge the ``efficient.json`` of several runs (e.g. parts run in parallel into separate
    folders) into one, and write its tables into ``out_dir``.

    All runs must share the sizes and teacher weights (``ValueError`` otherwise). Later files
    add what earlier ones lack: ablation settings, superpixel rows, budgets. The OpenESS
    linear probe of the main setting is the ``SLIC M=100`` row when that row is missing (the same
    run: the cache's default M).
    """
    studies = [load_efficient(p) for p in paths]
    if not studies:
        raise ValueError("no study to merge")
    keys = ("pretrain_steps", "finetune_steps", "probe_steps", "probe_pixels", "train_sequences",
            "test_sequences", "seed", "train_overrides")
    first = studies[0]
    for p, s in zip(paths, studies):
        if {k: s["config"].get(k) for k in keys} != {k: first["config"].get(k) for k in keys} or \
                s.get("teachers") != first.get("teachers"):
            raise ValueError(f"{p}: other sizes or teacher weights than {paths[0]}; cannot merge")
    merged = json.loads(json.dumps(first))
    for s in studies[1:]:
        for k in ("linear_probe", "setting", "class_names", "num_train", "num_test"):
            if not merged.get(k) and s.get(k):
                merged[k] = s[k]
        for init, rows in (s.get("budgets") or {}).items():      # budgets: union of the fractions
            merged.setdefault("budgets", {}).setdefault(init, {}).update(rows)
            merged["budgets"][init] = dict(sorted(merged["budgets"][init].items(), key=lambda kv: float(kv[0])))
        merged.setdefault("full", {}).update(s.get("full") or {})
        merged.setdefault("ablation", {}).update({k: v for k, v in (s.get("ablation") or {}).items()
                                                  if k not in merged["ablation"]})
        merged.setdefault("superpixels", {}).update(s.get("superpixels") or {})
        if s.get("superpixel_note"):
            merged["superpixel_note"] = s["superpixel_note"]
        for k, v in (s.get("checkpoints") or {}).items():
            merged.setdefault("checkpoints", {}).setdefault(k, {}).update(v)
        merged.setdefault("timings_s", {}).update({f"{k} ({Path(paths[studies.index(s)]).parent.name})": v
                                                   for k, v in (s.get("timings_s") or {}).items()})
    sp = merged.get("superpixels") or {}
    if sp and "SLIC M=100" not in sp and "openess" in (merged.get("linear_probe") or {}):
        sp["SLIC M=100"] = merged["linear_probe"]["openess"]
    if sp:
        merged["superpixels"] = dict(sorted(sp.items(), key=lambda kv: (not kv[0].startswith("SLIC"),
                                                                       int(kv[0].split("=")[-1]) if "=" in kv[0] else 0)))
    merged["merged_from"] = [str(p) for p in paths]
    merged["targets"] = check_targets(merged)
    write_efficient(merged, out_dir)
    return merged


def load_efficient(path) -> dict:
    """Read a previous run's ``efficient.json`` (``FileNotFoundError`` if absent)."""
    path = Path(path)
    if path.is_dir():
        path = path / "efficient.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found; make it with `openess reproduce --protocol efficient`")
    return json.loads(path.read_text())


__all__ = ["INITS", "INIT_LABELS", "PAPER_TABLE3", "PAPER_TABLE4", "PAPER_NOTE", "check_targets", "table3_markdown",
           "table4_markdown", "per_class_markdown", "superpixel_markdown", "plot_budgets", "write_efficient",
           "merge_studies", "load_efficient"]
