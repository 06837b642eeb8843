"""The annotation-efficient study's ablations: the comparison of a variant study with the bundled
one (hand-worked), and the claims docs/annotation_efficient.md makes of the three bundled ablations,
checked on the files (docs/build.py writes their figures)."""
import pytest

from openess_lite.experiments import compare as CMP
from openess_lite.experiments import report as R


def cells(setting, rows):
    """A fake study summarised the kit's way: ``rows`` maps (init, protocol) to per-seed test mIoU,
    seeds 0, 1, ..."""
    return R.summarize([{"setting": setting, "init": i, "protocol": p, "seed": s, "miou": m, "acc": 50.0, "iou": [m]}
                        for (i, p), scores in rows.items() for s, m in enumerate(scores)], {}, {}, class_names=["a"])


def test_variant_comparison_pairs_the_seeds_of_both_studies():
    """Hand-worked: random Full 30, 31, 32 becomes 33, 35, 34, so the change is 3, 4, 2: mean 3, sd 1,
    half-width t(0.975, 2) / sqrt(3) = 4.303 / 1.732 = 2.484. OpenESS - random is 10 on every seed in
    the base (an interval of width 0) and 8, 8, 11 in the variant (mean 9, sd sqrt(3), half-width 4.303).
    A base cell outside the variant (maskclip) is ignored."""
    base = cells("frame2recon", {("random", "full"): [30, 31, 32], ("openess", "full"): [40, 41, 42],
                                 ("maskclip", "full"): [1, 2, 3]})
    variant = cells("frame2recon", {("random", "full"): [33, 35, 34], ("openess", "full"): [41, 43, 45]})
    cmp = CMP.variant_comparison(base, variant, "frame2recon")
    assert cmp["seeds"] == [0, 1, 2] and set(cmp["rows"]) == {"random", "openess"}
    assert cmp["rows"]["random"]["full"] == {"base": pytest.approx(31), "variant": pytest.approx(34)}
    change = cmp["change"]["random"]["full"]
    assert (change["mean"], change["low"], change["high"]) == pytest.approx((3, 3 - 2.484, 3 + 2.484), abs=1e-3)
    gap = cmp["openess_minus_random"]["full"]
    assert (gap["base"]["mean"], gap["base"]["low"], gap["base"]["high"]) == pytest.approx((10, 10, 10))
    assert (gap["variant"]["low"], gap["variant"]["high"]) == pytest.approx((9 - 4.303, 9 + 4.303), abs=1e-3)


def test_variant_comparison_refuses_unpaired_seeds_and_missing_cells():
    """A variant measured on seeds 0 and 1 only cannot be paired with a 3-seed base row."""
    base = cells("frame2recon", {("random", "full"): [30, 31, 32]})
    with pytest.raises(ValueError, match="seeds"):
        CMP.variant_comparison(base, cells("frame2recon", {("random", "full"): [33, 35]}), "frame2recon")
    with pytest.raises(ValueError, match="no frame2voxel cells"):
        CMP.variant_comparison(base, cells("frame2recon", {("random", "full"): [33, 35, 34]}), "frame2voxel")


def test_plot_variant_draws_both_studies_means_and_the_target():
    """The bars are the two studies' means, in the initialisations' order; the floor is drawn per init."""
    base = cells("frame2recon", {("random", "full"): [30, 31, 32], ("openess", "full"): [40, 41, 42]})
    variant = cells("frame2recon", {("random", "full"): [33, 35, 34], ("openess", "full"): [41, 43, 45]})
    cmp = CMP.variant_comparison(base, variant, "frame2recon")
    ax = CMP.plot_variant(cmp, "full", floor={"random": 36.0})
    heights = [round(bar.get_height(), 6) for bar in ax.patches]
    assert heights == [31, 41, 34, 43]                    # bundled bars first, then the variant's
    assert [t.get_text().split("\n")[0] for t in ax.texts] == ["+3.0", "+2.0"]
    assert len(ax.collections) == 1                       # one floor line, for random only


# --- the three bundled ablations: what the documents claim of them holds in the files ----------------------------------------------------

ABLATIONS = R.ANNOTATION_EFFICIENT_DIR
BUNDLED = R.load_efficient(R.BUNDLED_STUDY)


def test_ablations_are_the_bundled_study_with_one_option_changed():
    """Same teachers, data, seeds and fine-tuning length as the bundled study; only the named option differs."""
    base = BUNDLED["config"]["table3"]
    for name, changed in (("recon_no_early_stop.json", {"patience": 1000, "lr_grid": [0.001]}),
                          ("pretrain500_voxel.json", {"pretrain_steps": 500}),
                          ("voxel_no_early_stop.json", {"patience": 1000, "lr_grid": [0.001]})):
        cfg = R.load_efficient(ABLATIONS / name)["config"]["table3"]
        assert cfg["teachers"] == base["teachers"] and cfg["data"] == base["data"], name
        for key in ("seeds", "epoch_scale", "probe_steps", "eval_every", "patience", "pretrain_steps", "lr_grid"):
            assert cfg[key] == changed.get(key, base[key]), (name, key)


def official_form(name: str, setting: str, protocols) -> dict:
    """An ablation without early stopping (``--patience 1000``) against the bundled study, on
    ``protocols``: every run its whole schedule at the learning rate the bundled hold-out chose, the
    cells that cannot change identical (every LP probe, every bundled run that used its whole schedule);
    returns the comparison and its counts."""
    study = R.load_efficient(ABLATIONS / name)
    assert all(s["lr"] == 0.001 for s in BUNDLED["schedules"].values())          # the pinned rate is the chosen one
    cmp = CMP.variant_comparison(BUNDLED, study, setting)
    assert list(cmp["rows"]) == list(R.INITS)
    caps = {p: s["max_steps"] for p, s in BUNDLED["schedules"].items()}
    tuned = [c for c in study["cells"] if c["protocol"] != "LP"]
    assert all(c["steps_run"] == caps[c["protocol"]] for c in tuned)              # every run its whole schedule
    assert all(cmp["change"][i]["LP"]["diffs"] == [0, 0, 0] for i in cmp["rows"])
    ran_out = {(c["init"], c["protocol"], c["seed"]) for c in BUNDLED["cells"] if c["setting"] == setting
               and c["protocol"] in protocols and c["steps_run"] == caps[c["protocol"]] and c["init"] in R.INITS}
    paired = {(i, p, s): d for i in cmp["rows"] for p in protocols
              for s, d in zip(cmp["seeds"], cmp["change"][i][p]["diffs"])}
    assert all(paired[k] == 0 for k in ran_out)                                  # the cells it cannot touch
    changes = [cmp["change"][i][p] for i in cmp["rows"] for p in protocols]
    lead = cmp["openess_minus_random"]
    return {"cmp": cmp, "ran_out": len(ran_out), "runs": len(paired), "identical": sum(d == 0 for d in paired.values()),
            "largest": max(abs(c["mean"]) for c in changes),
            "all_contain_0": all(c["low"] <= 0 <= c["high"] for c in changes), "lead": lead}


def test_early_stopping_ablation_at_full():
    """The first ablation at Full: what early stopping cost there."""
    f = official_form("recon_no_early_stop.json", "frame2recon", ["full"])     # all four inits, every run 480 steps
    cmp = f["cmp"]
    cap = BUNDLED["schedules"]["full"]["max_steps"]
    study = R.load_efficient(ABLATIONS / "recon_no_early_stop.json")
    full = [c for c in study["cells"] if c["protocol"] == "full"]
    assert len(full) == 12 and f["ran_out"] > 0                                    # some bundled Full runs kept
    bundled_full = [c for c in BUNDLED["cells"] if (c["setting"], c["protocol"]) == ("frame2recon", "full")]
    gap = {i: row["full"]["variant"] - row["LP"]["variant"] for i, row in cmp["rows"].items()}
    assert gap["random"] >= 10 and all(g < 10 for i, g in gap.items() if i != "random")
    # "cost the rows whose three runs had all stopped early": their change lies above 0 ...
    all_stopped = [i for i in R.INITS if all(c["steps_run"] < cap for c in bundled_full if c["init"] == i)]
    assert all_stopped == ["random", "maskclip"]
    assert all(cmp["change"][i]["full"]["low"] > 0 for i in all_stopped)
    # ... and the intervals of the rows that kept a run contain 0
    assert all(cmp["change"][i]["full"]["low"] < 0 < cmp["change"][i]["full"]["high"]
               for i in R.INITS if i not in all_stopped)
    means = [row["full"]["variant"] for row in cmp["rows"].values()]
    assert max(means) - min(means) < 1                   # "the four initialisations end within 1 mIoU of each other"
    rising, runs = CMP.still_improving({"cells": full})
    assert rising > runs / 2                             # "the official Full schedule ends while most runs still improve"
    patience = BUNDLED["config"]["table3"]["patience"]
    assert patience == 3                                 # "The study's patience (3 evaluations) is fixed"


def test_pretraining_ablation():
    cmp = CMP.variant_comparison(BUNDLED, R.load_efficient(ABLATIONS / "pretrain500_voxel.json"), "frame2voxel")
    assert set(cmp["rows"]) == set(R.INITS)
    assert cmp["change"]["random"]["LP"]["diffs"] == cmp["change"]["random"]["0.01"]["diffs"] == [0, 0, 0]
    label = ("maskclip", "dense_teacher", "openess")
    lead = cmp["openess_minus_random"]
    # "most of the 1 % shortfall", "the interval holds the +5 target"
    gained = lead["0.01"]["variant"]["mean"] - lead["0.01"]["base"]["mean"]
    assert gained > (5 - lead["0.01"]["base"]["mean"]) / 2
    assert lead["0.01"]["variant"]["low"] < 5 < lead["0.01"]["variant"]["high"]
    # "At LP OpenESS leads MaskCLIP's, but the dense teacher's gains the most and stays ahead"
    rows = {i: cmp["rows"][i]["LP"]["variant"] for i in label}
    assert rows["maskclip"] < rows["openess"] < rows["dense_teacher"], rows
    assert max(label, key=lambda i: cmp["change"][i]["LP"]["mean"]) == "dense_teacher"
    # "At 1 % the three end within 0.3 mIoU of each other, and OpenESS's differences from each
    # pseudo-label initialisation have intervals containing 0" (the variant's own paired intervals)
    at_1 = [cmp["rows"][i]["0.01"]["variant"] for i in label]
    assert max(at_1) - min(at_1) < 0.3
    variant_diffs = R.load_efficient(ABLATIONS / "pretrain500_voxel.json")["differences"]["frame2voxel"]["0.01"]
    for other in ("maskclip", "dense_teacher"):
        d = variant_diffs[f"openess - {other}"]
        assert d["low"] < 0 < d["high"], (other, d)


def test_early_stopping_ablation_at_the_budgets():
    """The first ablation at 1 % to 20 %: early stopping changed little there."""
    f = official_form("recon_no_early_stop.json", "frame2recon", ["0.01", "0.05", "0.1", "0.2"])
    assert f["runs"] == 48 and f["identical"] > f["runs"] / 2 and f["largest"] < 1   # "changed little"
    assert f["all_contain_0"]
    assert f["lead"]["0.01"]["variant"]["low"] < 0                               # the 1 % gain still not shown


def test_voxel_early_stopping_ablation():
    """The third ablation: frame2voxel's Table 3 half in the official form (no early stopping)."""
    f = official_form("voxel_no_early_stop.json", "frame2voxel", ["0.01", "0.05", "0.1", "0.2", "full"])
    assert f["runs"] == 60 and f["identical"] > f["runs"] / 2
    assert f["all_contain_0"]                                                    # "every change's interval contains 0"
    assert f["lead"]["0.01"]["variant"]["mean"] < 5                              # "not what keeps the 1 % gain under +5"
