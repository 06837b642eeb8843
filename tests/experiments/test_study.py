"""The annotation-efficient study: official-shape schedules, early stopping on a training
hold-out, cells with seeds, paired intervals, the paper's layouts, resuming, merging, the bundled
file and the paragraph docs/prose.py writes of it."""
import argparse
import ast
import json
import math
import re
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

import openess_lite
from openess_lite import cache as C
from openess_lite import evaluate as ev
from openess_lite import experiments as P
from openess_lite.commands import efficient_study as ES
from openess_lite.experiments import compare as CMP
from openess_lite.experiments import report as R
from openess_lite.experiments import cells as CS
from openess_lite.experiments import study as S
from openess_lite.datasets.samples import SampleFile
from openess_lite.superpixels import slic

from bench_modules import load_docs_module

ARCH = dict(feat_dim=8, network_kwargs={"base": 4, "levels": 2})
ROOT = Path(__file__).resolve().parents[2]
BUNDLED = R.BUNDLED_STUDY
prose = load_docs_module("prose")


@pytest.fixture(scope="module")
def toy(toy_splits):
    return {"train": toy_splits["train"], "test": toy_splits["test"],
            "tr": P.labelled_data(toy_splits["train"], "frame2voxel"),
            "te": P.labelled_data(toy_splits["test"], "frame2voxel")}


# --- the official schedule's shape and early stopping ------------------------------------------


def test_official_steps_hand_worked_and_similar_for_every_budget():
    # 1 % of 200 samples = 2 labelled, 1000 epochs, batch 8: 1000 * 2 / 8 = 250 steps;
    # full supervision: 20 epochs of 200 samples = 500 steps (twice a budget's, as in the configs).
    assert P.official_steps(0.01, 2, 8) == 250
    assert P.official_steps(1.0, 200, 8) == 500
    steps = [P.official_steps(f, round(f * 200), 8) for f in (0.01, 0.05, 0.10, 0.20)]
    assert steps == [250] * 4
    assert P.official_steps(0.01, 2, 8, scale=0.4) == 100
    assert P.official_steps(0.5, 100, 8) == math.ceil(10 / 0.5 * 100 / 8)   # unlisted budget: 10 / fraction epochs
    with pytest.raises(ValueError, match="n_labelled"):
        P.official_steps(0.01, 0, 8)


def test_early_stopping_keeps_the_best_holdout_weights(toy):
    tr, te = toy["tr"], toy["te"]
    holdout = te                                   # any labelled set serves the mechanism
    r = P.finetune(None, tr, te, 1.0, steps=6, batch_size=2, eval_every=2, patience=5, progress=False,
                   holdout=holdout, **ARCH)
    steps, scores = zip(*r["holdout_curve"])
    assert list(steps) == [2, 4, 6] and r["steps_run"] == 6
    assert r["holdout_miou"] == max(scores) and r["best_step"] == steps[int(np.argmax(scores))]
    # evaluated on the same data, the returned metrics are those of the best weights
    assert r["miou"] == pytest.approx(r["holdout_miou"])


def test_early_stopping_stops_after_patience_without_improvement(toy):
    r = P.finetune(None, toy["tr"], toy["te"], 1.0, steps=40, batch_size=2, eval_every=1, patience=1, lr=0.0,
                   progress=False, holdout=toy["te"], **ARCH)
    # lr 0: nothing changes after the first evaluation, so the second one does not improve: stop
    assert r["steps_run"] == 2 and r["best_step"] == 1 and len(r["holdout_curve"]) == 2


def test_one_budget_mask_in_the_library():
    """Only datasets.splits defines a label-budget mask; train.label_budget_mask is gone."""
    defs = []
    for path in (ROOT / "openess_lite").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and "budget" in node.name and "mask" in node.name:
                defs.append(f"{path.relative_to(ROOT)}:{node.name}")
    assert defs == ["openess_lite/datasets/splits.py:budget_mask"]


# --- cells and summaries -------------------------------------------------------------------------


def test_study_cells_share_cells_between_tables():
    cfg = P.EfficientConfig(seeds=(0, 1), budgets=(0.01, 0.2), superpixel_counts=(25, 100))
    cells = P.study_cells(cfg)
    assert len(cells) == len(set(cells))
    t3 = {(s, i, p) for s in ("frame2voxel", "frame2recon") for i in P.INITS for p in ("LP", "0.01", "0.2", "full")}
    t4 = {(s, i, p) for s in ("frame2voxel", "frame2recon", "frame2spike") for i in P.ABLATION_INITS
          for p in ("LP", "0.01", "0.2")}
    sp = {("frame2voxel", i, p) for i in ("openess_M25", "openess") for p in ("LP", "0.01")}
    assert {c[:3] for c in cells} == t3 | t4 | sp
    assert [c[0] for c in cells] == sorted((c[0] for c in cells), key=["frame2voxel", "frame2recon",
                                                                        "frame2spike"].index)
    assert {c[3] for c in cells} == {0, 1}


def _cell(s, i, p, seed, miou):
    return {"setting": s, "init": i, "protocol": p, "seed": seed, "miou": miou, "acc": miou + 50,
            "iou": [miou, miou + 2.0]}


def test_summarize_means_std_and_paired_intervals_by_hand():
    rnd, own, mc = [10.0, 12.0, 11.0], [30.0, 33.0, 31.0], [25.0, 27.0, 29.0]
    cells = [_cell("frame2voxel", i, "LP", k, v[k]) for i, v in (("random", rnd), ("openess", own), ("maskclip", mc))
             for k in range(3)]
    r = R.summarize(cells, {"table3": {"settings": ["frame2voxel"], "seeds": [0, 1, 2]}}, {}, class_names=["a", "b"])
    row = r["summary"]["frame2voxel"]["openess"]["LP"]
    assert row["miou_mean"] == pytest.approx(np.mean(own)) and row["miou_std"] == pytest.approx(np.std(own, ddof=1))
    assert row["iou_mean"] == pytest.approx([np.mean(own), np.mean(own) + 2])
    d = r["differences"]["frame2voxel"]["LP"]["openess - random"]
    diffs = np.subtract(own, rnd)
    half = 4.302652729911275 * diffs.std(ddof=1) / math.sqrt(3)       # t(0.975, 2 dof)
    assert (d["low"], d["high"]) == pytest.approx((diffs.mean() - half, diffs.mean() + half))
    assert set(r["differences"]["frame2voxel"]["LP"]) == {"openess - random", "openess - maskclip"}
    t = r["targets"]["frame2voxel_LP_openess_minus_random"]
    assert t["met"] is True and t["low"] == pytest.approx(d["low"])   # +20.3 >= 15 and interval above 0


def test_targets_follow_the_numbers():
    cells = [_cell("frame2voxel", i, p, k, v + k) for k in range(2)
             for i, p, v in (("random", "LP", 5.0), ("openess", "LP", 25.0), ("random", "full", 40.0),
                             ("openess", "full", 30.0), ("f2e_only", "LP", 26.0), ("dense_teacher", "LP", 20.0))]
    t = R.summarize(cells, {}, {}, class_names=["a", "b"])["targets"]
    assert t["frame2voxel_random_full_ge_lp_plus_10"]["met"] is True
    assert t["frame2voxel_openess_full_ge_lp_plus_10"]["met"] is False       # 30.5 < 25.5 + 10
    assert t["frame2voxel_LP_f2e_t2e_ge_each_alone"]["met"] is False          # F2E only 26.5 > both 25.5


# --- the whole study, tiny ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def study(toy, tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "results"
    cfg = P.EfficientConfig(settings=("frame2voxel",), table3_settings=("frame2voxel",), seeds=(0, 1),
                            pretrain_steps=2, epoch_scale=0.01, lr_grid=(1e-5, 1e-3), eval_every=1, patience=1,
                            holdout_fraction=0.2, probe_steps=10, probe_pixels=300, budgets=(0.25,),
                            superpixel_counts=(8, 100), train_overrides=dict(batch_size=2, **ARCH))
    logs = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = P.run_efficient(out, str(toy["train"]), test=str(toy["test"]), config=cfg, progress=False,
                                 log=logs.append, cache_dir=out.parent / "caches")
    return {"out": out, "result": result, "cfg": cfg, "logs": logs, "caches": out.parent / "caches"}


def test_superpixel_study_shares_one_teacher_cache(study, toy):
    """Only the superpixels depend on M: one teacher cache (the main job's M = 100) serves every M,
    and the M = 8 row's maps are SLIC at M = 8 with the cache's compactness (computed directly here)."""
    assert len(list(study["caches"].glob("*.h5"))) == 1
    with SampleFile(toy["train"]) as sf:
        frames = sf.frames()[:2]
    params = C.CacheParams()
    maps = S.superpixel_maps(frames, 8, compactness=params.slic_compactness)
    for frame, got in zip(frames, maps):
        assert torch.equal(got, torch.from_numpy(slic(frame, 8, compactness=params.slic_compactness).astype(np.int64)))
    assert int(maps[0].max()) + 1 < 40        # far fewer segments than the cache's M = 100


def test_study_writes_the_paper_layouts(study):
    out, r = study["out"], study["result"]
    for name in ("table3_annotation_efficient.md", "table3_annotation_efficient.json", "table4_ablation.md",
                 "table4_ablation.json", "per_class.md", "superpixels.md", "superpixels.json", "efficient.json",
                 "figures/miou_vs_budget_frame2voxel.png", "figures/superpixels.png"):
        assert (out / name).stat().st_size > 0, name
    t3 = (out / "table3_annotation_efficient.md").read_text()
    assert "| LP | 25% | Full |" in t3 and " ± " in t3 and "OpenESS − Random init." in t3
    assert "| Random init. | 6.70 | 26.62 | 31.22 | 33.67 | 41.31 | 54.96 |" in t3      # the paper's block
    assert "not comparable in absolute terms" in t3 and "?" not in t3
    t4 = (out / "table4_ablation.md").read_text()
    assert "| ✓ | ✓ |" in t4 and "Kit 25%" in t4 and "55.61" in t4
    assert "Paper DSEC OpenESS | 44.26" in (out / "per_class.md").read_text()
    assert "| SLIC M=8 |" in (out / "superpixels.md").read_text()
    assert P.load_efficient(out) == json.loads((out / "efficient.json").read_text())
    assert len(r["cells"]) == len(P.study_cells(study["cfg"]))
    assert r["summary"]["frame2voxel"]["openess"]["0.25"]["seeds"] == [0, 1]


def test_schedules_chosen_on_the_training_holdout_and_recorded(study, toy):
    r, reused = study["result"], 0
    assert set(r["schedules"]) == {"0.01", "0.25", "full"}          # 0.01: the superpixel study's budget
    for p, s in r["schedules"].items():
        assert s["lr"] in (1e-5, 1e-3) and set(s["holdout_mean_miou"]) == {"1e-05", "0.001"}
        best = max(s["holdout_mean_miou"], key=s["holdout_mean_miou"].get)
        assert s["lr"] == float(best)
        ft = [c for c in r["cells"] if c["protocol"] == p]
        assert ft and all(c["lr"] == s["lr"] and 1 <= c["best_step"] <= c["steps_run"] <= s["max_steps"] for c in ft)
        for cell in (c for c in ft if c["init"] in S.SELECTION_INITS and c["seed"] == 0):
            chosen = s["grid"][f"{s['lr']:g}"][cell["init"]]      # the selection run at the chosen lr is the cell
            assert cell["miou"] == chosen["miou"] and cell["holdout_curve"] == chosen["holdout_curve"]
            reused += 1
    assert reused == 5          # random and OpenESS at 25 % and full, OpenESS at 1 % (superpixel study)
    cfg = r["config"]["table3"]
    # hold-out and fit are the toy train file's two sequences; the test file is never used to choose
    assert cfg["num_fit"] == 4 and cfg["num_holdout"] == 4 and cfg["num_test"] == len(toy["te"])


def test_config_describes_every_part(study):
    r = study["result"]
    assert set(r["config"]) == set(P.PARTS)
    for part, c in r["config"].items():
        assert c["seeds"] == [0, 1] and c["teachers"] and c["identity"]


def test_study_resumes_cell_by_cell(study, toy):
    cells = sorted((study["out"] / "cells").glob("*.json"))
    assert len(cells) == len(study["result"]["cells"]) + 3 * 2 * 2   # + selection: 3 budgets x 2 lr x 2 inits
    victim = study["out"] / "cells" / "frame2voxel__random__LP__s1.json"
    before = {p: p.stat().st_mtime_ns for p in cells if p != victim}
    victim.unlink()                                                    # an interrupted study: one cell missing
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = P.run_efficient(study["out"], str(toy["train"]), test=str(toy["test"]), config=study["cfg"],
                                progress=False, log=lambda *a: None, cache_dir=study["caches"])
    assert victim.exists()
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())      # nothing else re-measured
    assert again["summary"] == study["result"]["summary"]                  # the same numbers (seeded)


def test_study_resumes_on_a_new_machine_from_its_results_file(study, toy, tmp_path, monkeypatch):
    """``resume_from``: a fresh OUT (no cells, no checkpoints) seeded from the finished study's
    efficient.json measures nothing and gives the same numbers; cells of another identity are ignored."""
    def no_training(*a, **k):
        raise AssertionError("a cell was measured again")

    monkeypatch.setattr(S._Study, "run_cell", no_training)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = P.run_efficient(tmp_path / "new", str(toy["train"]), test=str(toy["test"]), config=study["cfg"],
                                progress=False, log=lambda *a: None, cache_dir=study["caches"],
                                resume_from=[study["out"] / "efficient.json"])
    assert again["summary"] == study["result"]["summary"]
    other = CS.CellStore(tmp_path / "other", "another-identity")
    assert CS.import_cells([study["out"] / "efficient.json"], other, log=lambda *a: None) == 0
    assert not list((tmp_path / "other").glob("*.json"))


def test_a_pack_of_the_cell_store_resumes_a_study_midway(study, toy, tmp_path, monkeypatch):
    """``--pack-cells``: the cells of an unfinished study (here: one missing) packed into one file; a
    fresh OUT resumed from it measures only the missing cell and gives the finished study's numbers."""
    store = tmp_path / "half"
    (store / "cells").mkdir(parents=True)
    missing = "frame2voxel__openess__LP__s1.json"
    for f in (study["out"] / "cells").glob("*.json"):
        if f.name != missing:
            (store / "cells" / f.name).write_text(f.read_text())
    pack = tmp_path / "committed" / "pack.json"
    assert CS.pack_cells(store, pack) == len(list((study["out"] / "cells").glob("*.json"))) - 1
    assert json.loads(pack.read_text())["format"] == CS.PACK_FORMAT
    parser = argparse.ArgumentParser()
    ES.configure_parser(parser)
    by_cli = tmp_path / "by_cli.json"
    assert ES.main(parser.parse_args(["--out", str(store), "--pack-cells", str(by_cli)])) == 0
    assert json.loads(by_cli.read_text()) == json.loads(pack.read_text())
    measured = []
    real = S._Study.run_cell
    monkeypatch.setattr(S._Study, "run_cell", lambda self, *a, **k: measured.append(a) or real(self, *a, **k))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = P.run_efficient(tmp_path / "new", str(toy["train"]), test=str(toy["test"]), config=study["cfg"],
                                progress=False, log=lambda *a: None, cache_dir=study["caches"], resume_from=[pack])
    assert measured == [("frame2voxel", "openess", "LP", 1)]
    assert again["summary"] == study["result"]["summary"]


def test_cli_study_without_budgets_and_without_early_stopping(monkeypatch):
    """``--budgets`` alone leaves only LP and Full (Table 3's ends), ``--patience`` reaches the config
    (and the cells' identity), and a patience below one evaluation is refused before anything runs."""
    parser = argparse.ArgumentParser()
    ES.configure_parser(parser)
    seen = {}
    monkeypatch.setattr(ES, "run_efficient", lambda out, data, **kw: seen.update(kw))
    assert ES.main(parser.parse_args(["--budgets", "--patience", "1000", "--parts", "table3"])) == 0
    cfg = S.EfficientConfig(**{k: seen[k] for k in ("budgets", "patience", "parts")})
    assert cfg.protocols == ("LP", "full") and cfg.patience == 1000
    assert S._identity(cfg, {}, "synthetic") != S._identity(replace(cfg, patience=3), {}, "synthetic")
    with pytest.raises(ValueError, match="patience"):
        S.EfficientConfig(patience=0)
    default = S.EfficientConfig()
    assert (default.patience, default.eval_every) == (3, 20)          # the documented defaults


def test_pack_refuses_an_empty_store(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing to pack"):
        CS.pack_cells(tmp_path, tmp_path / "pack.json")


def test_merge_keeps_each_parts_config(study, tmp_path):
    r = study["result"]
    a = {**r, "cells": [c for c in r["cells"] if c["seed"] == 0], "config": {"table3": r["config"]["table3"]}}
    b = {**r, "cells": [c for c in r["cells"] if c["seed"] == 1],
         "config": {"superpixels": {**r["config"]["superpixels"], "pretrain_steps": 99}}}
    for name, s in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "efficient.json").write_text(json.dumps(s))
    merged = P.merge_studies([tmp_path / "a", tmp_path / "b"], tmp_path / "out")
    assert merged["config"]["table3"]["source"].endswith("a") and merged["config"]["superpixels"]["pretrain_steps"] == 99
    assert merged["summary"] == r["summary"]                            # the union of the cells
    bad = {**b, "config": {"table3": {**r["config"]["table3"], "identity": "other"}}}
    (tmp_path / "b" / "efficient.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="cannot merge"):
        P.merge_studies([tmp_path / "a", tmp_path / "b"], tmp_path / "out2")


# --- the bundled file --------------------------------------------------------------


def test_bundled_file_loads_with_a_config_for_every_part():
    r = P.load_efficient(BUNDLED)
    raw = json.loads(BUNDLED.read_text())
    assert set(r["config"]) >= {"table3", "table4", "superpixels"}
    if "cells" not in raw:       # the old one-seed format, converted on load: every number kept
        n = (len(raw["linear_probe"]) + sum(map(len, raw["budgets"].values())) + len(raw["full"])
             + sum(len(v) for s, v in raw["ablation"].items() if s != raw["setting"])
             + sum(1 for k in raw["superpixels"] if k != "SLIC M=100")
             + sum(1 for row in raw["ablation"][raw["setting"]] if row == "F2E only"))
        assert len(r["cells"]) == n
        assert r["summary"]["frame2voxel"]["openess"]["0.01"]["miou_mean"] == raw["budgets"]["openess"]["0.01"]["miou"]


def test_lp_ablation_ordering_holds_in_the_bundled_file():
    """docs/annotation_efficient.md ("What limits it"): OpenESS does not lead the pseudo-label initialisations at LP, and at
    LP F2E + T2E is above F2E alone in every setting and below T2E alone (Table 4's rows)."""
    r = P.load_efficient(BUNDLED)
    lp = {s: {i: R.cell_mean(r, s, i, "LP") for i in ("f2e_only", "dense_teacher", "openess")} for s in r["summary"]}
    assert len(lp) == 3
    assert all(m["f2e_only"] < m["openess"] < m["dense_teacher"] for m in lp.values()), lp
    assert R.cell_mean(r, "frame2voxel", "openess", "LP") < max(
        R.cell_mean(r, "frame2voxel", i, "LP") for i in ("maskclip", "dense_teacher"))


def test_limits_claims_hold_in_the_bundled_file():
    """What docs/annotation_efficient.md ("What limits it") claims of the bundled study: the still-improving
    runs by budget, Full against LP + 10 on frame2recon with its early-stopped runs, the 1 % gains, the spike rows' range against the LP
    target, and the CPU time; every figure recomputed from the bundled file's cells."""
    r = P.load_efficient(BUNDLED)
    fine_tuned = [c for c in r["cells"] if c["protocol"] != "LP"]
    rising = {p: sum(c["best_step"] == c["steps_run"] for c in fine_tuned if c["protocol"] == p)
              for p in ("0.01", "0.05", "0.1", "0.2", "full")}                  # a slow count, not still_improving
    assert sum(rising.values()) == CMP.still_improving(r)[0]
    assert rising["0.2"] + rising["full"] > sum(rising.values()) / 2        # "the largest budgets"
    # Full >= LP + 10: every init on voxel grids, random only on reconstructions
    full_minus_lp = {(s, i): R.cell_mean(r, s, i, "full") - R.cell_mean(r, s, i, "LP")
                     for s in ("frame2voxel", "frame2recon") for i in R.INITS}
    assert [i for i in R.INITS if full_minus_lp["frame2recon", i] >= 10] == ["random"]
    assert all(full_minus_lp["frame2voxel", i] >= 10 for i in R.INITS)
    pretrained_lp = {s: [R.cell_mean(r, s, i, "LP") for i in R.INITS if i != "random"] for s in ("frame2voxel", "frame2recon")}
    assert min(pretrained_lp["frame2recon"]) > max(pretrained_lp["frame2voxel"])     # "already strong"
    cap = r["schedules"]["full"]["max_steps"]
    recon_full = [c for c in fine_tuned if c["setting"] == "frame2recon" and c["protocol"] == "full"]
    stopped = [c["miou"] for c in recon_full if c["steps_run"] < cap]
    went_on = [c["miou"] for c in recon_full if c["steps_run"] == cap]
    assert max(stopped) < min(went_on)                                   # the two groups do not overlap
    # 1 %: 2 labelled samples; the gain real on voxel and recon, under +5 everywhere
    assert {c["labelled"] for c in fine_tuned if c["protocol"] == "0.01"} == {2}
    gain = {s: r["differences"][s]["0.01"]["openess - random"] for s in r["summary"]}
    assert gain["frame2voxel"]["low"] > 0 and gain["frame2recon"]["low"] <= 0 <= gain["frame2recon"]["high"]
    assert all(g["mean"] < 5 for g in gain.values())
    spikes = r["summary"]["frame2spike"]
    means = [spikes[i][p]["miou_mean"] for i in spikes for p in ("0.05", "0.1", "0.2")]
    lp = R.cell_mean(r, "frame2spike", "openess", "LP")
    needed = R.cell_mean(r, "frame2spike", "random", "LP") + 15
    assert len(means) == 3 * len(R.ABLATION_INITS)
    assert max(means) - min(means) < 2 and abs(lp - max(means)) < 2 and max(means) < needed   # "hardly moves"
    free_steps = json.loads((ROOT / "data" / "annotation_free" / "run.json").read_text())["steps"]
    assert (r["config"]["table3"]["pretrain_steps"], free_steps) == (60, 500)
    assert r["timings_s"]["wall_s"] > 3600
    ft_hours = sum(c["seconds"] for c in fine_tuned) / 3600
    assert ft_hours > 2        # "cannot fit 60 minutes on two cores" (2 CPU-hours): fine-tuning alone took more


def test_sentence_numbers_come_from_the_file(study):
    text = prose.efficient_sentence(study["result"])
    d = study["result"]["differences"]["frame2voxel"]["LP"]["openess - random"]
    assert f"{d['mean']:+.1f} mIoU at LP (95 % interval {d['low']:+.1f} to {d['high']:+.1f})" in text
    assert re.search(r"2 seeds, \d+ cells", text)


def test_sentence_states_wall_time_and_cpu_hours_from_the_timings(study):
    """The sentence's times are the file's: wall_s in minutes and runs_s (core-seconds) in CPU-hours
    (hand-worked: 5,400 s of wall time is 90 min; 9,000 core-seconds are 2.5 CPU-hours)."""
    result = {**study["result"], "timings_s": {"total_s": 3.0, "cells_s": 8000.0, "runs_s": 9000.0, "wall_s": 5400.0}}
    text = prose.efficient_sentence(result)
    assert text.endswith("It took 90 min of wall time in all (`timings_s`). Its runs took 2.5 CPU-hours.")


def test_notebook_08_quotes_no_number_of_its_own():
    """Notebook 08's text words its results from the bundled file at run time: no result figure
    (a decimal number) is typed into its markdown cells."""
    src = (ROOT / "notebooks" / "src" / "08_annotation_efficient.py").read_text()
    markdown = "\n".join(block for block in src.split("# %%") if block.startswith(" [markdown]"))
    assert not re.findall(r"\d+\.\d+", markdown.replace("1e-5", ""))
    assert "NOT met" not in src and "targets met" not in src
    assert "notebook 09" in markdown.lower()


def test_wall_time_is_how_long_some_run_was_going():
    """Two processes splitting a study overlap in time, and a study resumed in a later session has a
    break: the wall time is the union of the runs' intervals, neither the sum of their seconds nor first
    start to last end. Hand-worked: cells 0-10 s and 4-12 s, selection run 1-3 s, then a break and a
    cell 1100-1105 s: 12 + 5 = 17 s. The CPU seconds add every run once: 10 + 8 + 2 + 5 = 25."""
    cells = [{"started_at": 100.0, "ended_at": 110.0, "seconds": 10.0},
             {"started_at": 104.0, "ended_at": 112.0, "seconds": 8.0},
             {"started_at": 1100.0, "ended_at": 1105.0, "seconds": 5.0}]
    chosen = {"started_at": 101.0, "ended_at": 103.0, "seconds": 2.0}
    schedules = {"0.01": {"grid": {"1e-05": {"random": chosen}}}}
    assert CS.study_wall_s(cells, schedules) == pytest.approx(17.0)
    assert CS.study_wall_s(cells + [dict(chosen)], schedules) == pytest.approx(17.0)   # a cell copied from it
    assert CS.study_run_s(cells + [dict(chosen)], schedules) == pytest.approx(25.0)     # counted once
    assert CS.study_wall_s(cells + [{"seconds": 1.0}], schedules) is None      # a cell without clocks


def test_wall_time_matches_a_slow_second_by_second_count():
    """Property: on random overlapping intervals (whole seconds), the union's length is the number of
    seconds during which at least one run was going, counted one by one."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        starts = rng.integers(0, 200, size=8)
        runs = [{"started_at": float(a), "ended_at": float(a + d), "seconds": float(d)}
                for a, d in zip(starts, rng.integers(1, 40, size=8))]
        busy = sum(any(r["started_at"] <= t < r["ended_at"] for r in runs) for t in range(300))
        assert CS.study_wall_s(runs, {}) == pytest.approx(busy)


def test_from_end_splits_a_study_between_two_processes(study, toy, tmp_path):
    """A second process with ``from_end`` works through the cells from the last one; on a finished
    study it measures nothing and gives the same numbers."""
    out = tmp_path / "results"
    cfg = replace(study["cfg"], superpixel_counts=(100,), seeds=(0,))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = P.run_efficient(out, str(toy["train"]), test=str(toy["test"]), config=cfg, progress=False,
                            log=lambda *a: None, cache_dir=study["caches"], from_end=True)
    recs = [json.loads(p.read_text()) for p in (out / "cells").glob("*.json") if not p.name.startswith("select")]
    measured = sorted(recs, key=lambda rec: rec["started_at"])
    order = [CS.cell_key(*c) for c in S.study_cells(cfg)]
    ran = [rec["key"] for rec in measured if rec["protocol"] == "LP"]     # fine-tuned seed-0 cells come from selection
    assert ran == sorted(ran, key=order.index, reverse=True)
    assert r["timings_s"]["wall_s"] > 0


def test_rounded_rounds_floats_only_and_keeps_the_layout():
    got = R.rounded({"a": [1.234567, 2, None, "x"], "b": {"c": 0.00004999}, "d": (3.14159,), "e": 0.0}, 4)
    assert got == {"a": [1.2346, 2, None, "x"], "b": {"c": 4.999e-05}, "d": [3.1416], "e": 0.0}


def test_rounded_never_turns_the_official_learning_rate_into_zero():
    assert R.rounded({"lr": 1e-5, "lr_grid": [1e-5, 1e-4]}, 4) == {"lr": 1e-5, "lr_grid": [1e-5, 1e-4]}


def test_still_improving_counts_curves_that_peak_at_their_last_evaluation():
    cells = [{"protocol": "0.01", "holdout_curve": [[10, 1.0], [20, 3.0]]},        # best at the end
             {"protocol": "full", "holdout_curve": [[10, 5.0], [20, 4.0]]},        # peaked earlier
             {"protocol": "LP", "holdout_curve": [[10, 1.0], [20, 9.0]]}]          # a probe: not a fine-tune
    assert CMP.still_improving({"cells": cells}) == (1, 2)
