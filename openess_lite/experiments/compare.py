"""Comparing the cells of annotation-efficient studies: what a study file supports about OpenESS
against each initialisation (:func:`gain_claims`), and what one change of the study's options did
(:func:`variant_comparison`: paired by seed; :func:`schedule_comparison`: two fine-tuning lengths).

Also the study's layout that :mod:`~openess_lite.experiments.report` shares: the initialisations,
the paper's column names for the protocols, and a cell's mean over seeds.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ..evaluate import paired_difference_interval

INITS = ("random", "maskclip", "dense_teacher", "openess")
INIT_LABELS = {"random": "Random init.", "maskclip": "MaskCLIP pseudo-labels (distilled)",
               "dense_teacher": "Dense-teacher pseudo-labels (distilled; stand-in for FC-CLIP)",
               "openess": "OpenESS (F2E + T2E)", "f2e_only": "F2E only"}

CONFIDENCE = 0.95


def column_label(protocol: str) -> str:
    """``'LP'``, ``'0.01'`` ... ``'full'`` -> the paper's column names ``LP``, ``1%``, ``Full``."""
    if protocol in ("LP", "full"):
        return {"LP": "LP", "full": "Full"}[protocol]
    return f"{float(protocol) * 100:g}%"


def protocol_order(p: str) -> float:
    """LP first, then the budgets by size, then full supervision."""
    return {"LP": -1.0, "full": 2.0}[p] if p in ("LP", "full") else float(p)


def cell_mean(result: dict, setting: str, init: str, protocol: str):
    """Mean mIoU of a cell over seeds (None if not measured)."""
    return ((result.get("summary") or {}).get(setting, {}).get(init, {}).get(protocol) or {}).get("miou_mean")


def plot_variant(cmp: dict, protocol: str, ax=None, names=("bundled", "variant"), floor=None):
    """One column of :func:`variant_comparison` as paired bars: per initialisation, the bundled study's
    mean and the variant's (test mIoU %, over the seeds), with the paired change's 95 % interval
    written above. ``floor``: ``{init: value}`` drawn as a short black line per initialisation (a
    target, e.g. LP + 10)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3.4))
    inits = [i for i in cmp["rows"] if protocol in cmp["rows"][i]]
    x = np.arange(len(inits))
    for k, (key, name) in enumerate(zip(("base", "variant"), names)):
        ax.bar(x + (k - 0.5) * 0.38, [cmp["rows"][i][protocol][key] for i in inits], 0.38, label=name)
    for xi, i in zip(x, inits):
        d = cmp["change"][i][protocol]
        top = max([*cmp["rows"][i][protocol].values(), *([floor[i]] if floor and i in floor else [])]) + 0.5
        ax.annotate(f"{d['mean']:+.1f}\n[{d['low']:+.1f}, {d['high']:+.1f}]", (xi, top), ha="center",
                    va="bottom", fontsize=7)
        if floor and i in floor:
            ax.hlines(floor[i], xi - 0.4, xi + 0.4, color="k", lw=1.5)
    ax.set_xticks(x, [INIT_LABELS[i].split(" (")[0].replace(" pseudo-labels", "") for i in inits], fontsize=8)
    ax.set_ylabel("test mIoU (%)")
    ax.set_ylim(0, ax.get_ylim()[1] * 1.12)             # room for the intervals above the bars
    ax.set_title(f"{cmp['setting']}, {column_label(protocol)}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    return ax


def gain_claims(result: dict, setting: str, protocols=("LP", "0.01")) -> list:
    """What the file supports about OpenESS against each other initialisation, per protocol.

    Each claim is a dict ``comparison`` (``'openess - X'``), ``protocol``, ``mean``, ``low``,
    ``high`` (None with one seed) and ``verdict``: ``'gain'`` (the interval lies above 0),
    ``'loss'`` (below 0), ``'not resolved'`` (it straddles 0) or ``'one seed'`` (no interval;
    ``mean`` is then the plain difference). Notebook 08 words its text from these and asserts
    each ``'gain'`` by its lower bound.
    """
    claims = []
    for p in protocols:
        own = cell_mean(result, setting, "openess", p)
        for other in ("random", "maskclip", "dense_teacher"):
            d = ((result.get("differences") or {}).get(setting, {}).get(p) or {}).get(f"openess - {other}")
            ref = cell_mean(result, setting, other, p)
            if d:
                verdict = "gain" if d["low"] > 0 else "loss" if d["high"] < 0 else "not resolved"
                claims.append({"comparison": f"openess - {other}", "protocol": p, "mean": d["mean"], "low": d["low"],
                               "high": d["high"], "verdict": verdict})
            elif own is not None and ref is not None:
                claims.append({"comparison": f"openess - {other}", "protocol": p, "mean": own - ref, "low": None,
                               "high": None, "verdict": "one seed"})
    return claims


def claim_sentence(claim: dict) -> str:
    """One claim of :func:`gain_claims` in words, with its numbers."""
    other = INIT_LABELS[claim["comparison"].split(" - ")[1]].split(" (")[0]
    head = f"{column_label(claim['protocol'])}: OpenESS − {other} = {claim['mean']:+.1f} mIoU"
    if claim["verdict"] == "one seed":
        return head + " (one seed: no interval, so no claim either way)"
    words = {"gain": "a gain: the whole interval is above 0", "loss": "a loss: the whole interval is below 0",
             "not resolved": "not resolved: the interval includes 0"}[claim["verdict"]]
    return head + f", 95 % interval [{claim['low']:+.1f}, {claim['high']:+.1f}]: {words}"


def schedule_comparison(short: dict, long: dict, setting: str = "frame2voxel") -> dict:
    """The cells two studies share, at their two fine-tuning lengths (``config.epoch_scale``).

    ``long`` may hold a subset of ``short``'s grid (e.g. one setting, LP / 1 % / Full): only its
    initialisations and protocols are compared. Returns ``{"epoch_scale", "inits", "protocols",
    "full_minus_lp": {init: {"short", "long"}},
    "openess_minus_random": {protocol: {"short", "long"}}`` (paired intervals) ``, "still_improving":
    {"short", "long"}`` ((runs whose best hold-out evaluation was their last, fine-tuning runs) over
    the compared cells) ``, "lr": {protocol: {"short", "long"}}}``.
    """
    both = {"short": short, "long": long}
    protocols = [p for p in ("LP", "0.01", "0.05", "0.1", "0.2", "full")
                 if any(cell_mean(long, setting, i, p) is not None for i in INITS)]
    inits = [i for i in INITS if all(cell_mean(long, setting, i, p) is not None for p in protocols)]
    if not protocols or not inits:
        raise ValueError(f"the longer study has no complete {setting} row to compare")

    def scale(result):
        return next(iter(result["config"].values()))["epoch_scale"]

    def rising(result):   # still_improving over the compared cells only
        compared = [c for c in result["cells"] if c["setting"] == setting and c["init"] in inits
                    and c["protocol"] in protocols]
        return list(still_improving({"cells": compared}))

    diffs = {k: (r.get("differences") or {}).get(setting, {}) for k, r in both.items()}
    return {
        "setting": setting, "epoch_scale": {k: scale(r) for k, r in both.items()}, "inits": inits,
        "protocols": protocols,
        "full_minus_lp": {i: {k: cell_mean(r, setting, i, "full") - cell_mean(r, setting, i, "LP")
                              for k, r in both.items()} for i in inits} if "full" in protocols else {},
        "openess_minus_random": {p: {k: (diffs[k].get(p) or {}).get("openess - random") for k in both}
                                 for p in protocols if p != "LP" and {"openess", "random"} <= set(inits)},
        "still_improving": {k: rising(r) for k, r in both.items()},
        "lr": {p: {k: ((r.get("schedules") or {}).get(p) or {}).get("lr") for k, r in both.items()}
               for p in protocols if p != "LP"},
    }


def variant_comparison(base: dict, variant: dict, setting: str) -> dict:
    """What one change of the study's options (a longer pre-training, no early stopping) did, on the
    rows a ``variant`` study shares with the ``base`` study, seed by seed.

    Both studies must hold the same seeds in each row, so seed ``s`` of a row shares its data order
    (and, where the change leaves it alone, its pre-training) in both. Returns ``{"setting", "seeds",
    "rows": {init: {protocol: {"base", "variant"}}}`` (means over the seeds) ``, "change": {init:
    {protocol: interval}}`` (variant − base, paired by seed,
    :func:`~openess_lite.evaluate.paired_difference_interval`) ``, "openess_minus_random": {protocol:
    {"base", "variant"}}`` (each study's stored ``differences``, where the variant has both rows)``}``."""
    rows = (variant.get("summary") or {}).get(setting, {})
    if not rows:
        raise ValueError(f"the variant study has no {setting} cells")
    seeds = next(iter(next(iter(rows.values())).values()))["seeds"]
    out = {"setting": setting, "seeds": seeds, "rows": {}, "change": {}, "openess_minus_random": {}}
    for init in sorted(rows, key=lambda i: INITS.index(i) if i in INITS else len(INITS)):
        for protocol in sorted(rows[init], key=protocol_order):
            own = ((base["summary"].get(setting) or {}).get(init) or {}).get(protocol)
            new = rows[init][protocol]
            for name, row in (("base", own), ("variant", new)):
                if row is None or row["seeds"] != seeds:
                    raise ValueError(f"{name} study's {setting} {init} {protocol} has seeds "
                                     f"{None if row is None else row['seeds']}, not {seeds}")
            out["rows"].setdefault(init, {})[protocol] = {"base": own["miou_mean"], "variant": new["miou_mean"]}
            out["change"].setdefault(init, {})[protocol] = paired_difference_interval(
                new["miou_seeds"], own["miou_seeds"], CONFIDENCE)
    for protocol, diffs in variant.get("differences", {}).get(setting, {}).items():
        if "openess - random" in diffs:
            out["openess_minus_random"][protocol] = {
                "base": base["differences"][setting][protocol]["openess - random"], "variant": diffs["openess - random"]}
    return out


def still_improving(result: dict) -> tuple:
    """``(n, total)``: of the fine-tuning cells with a hold-out curve, how many had their best
    hold-out mIoU at their last evaluation (not converged when their schedule ended)."""
    curves = [c["holdout_curve"] for c in result.get("cells", []) if c.get("protocol") != "LP" and c.get("holdout_curve")]
    rising = sum(1 for curve in curves if max(curve, key=lambda point: point[1])[0] == curve[-1][0])
    return rising, len(curves)


__all__ = ["INITS", "INIT_LABELS", "CONFIDENCE", "column_label", "protocol_order", "cell_mean", "gain_claims",
           "claim_sentence", "schedule_comparison", "variant_comparison", "still_improving", "plot_variant"]
