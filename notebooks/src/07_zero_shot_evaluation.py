# ---
# jupyter:
#   jupytext:
#     cell_metadata_filter: -all
#     notebook_metadata_filter: kernelspec
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.6
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 07 · Zero-shot evaluation: events only, any prompt, scored like the paper
#
# After distillation (notebook 06) the frames and the CLIP image towers are gone. What remains is
# the event network and the CLIP **text** embeddings of the class prompts: each pixel takes the class
# whose text embedding is most similar to its feature. This notebook scores that, the way the paper
# does (mIoU and pixel accuracy from a confusion matrix), beside the teachers that produced the
# pseudo-labels, and lays the numbers out as the paper's tables.
#
# **What you will learn**
# 1. zero-shot segmentation: features $\cdot$ text embeddings, argmax;
# 2. the confusion matrix, and how mIoU, per-class IoU and accuracy come out of it (and what
#    happens to a class that never appears);
# 3. how to read the kit's Table-1 layout next to the paper's real-DSEC numbers (not comparable in
#    absolute terms: the orderings are the point);
# 4. with three seeds and paired intervals, which differences between methods hold, which
#    frame features F2E should distil, and whether the weight of T2E in the loss explains the gap;
# 5. per class, where the event network matches, beats or trails its teacher's frame pseudo-labels.

# %%
# %matplotlib inline
import json, os, time, warnings

import matplotlib.pyplot as plt
import numpy as np
import torch
from IPython.display import Markdown, display
from scipy import stats

from openess_lite import DATA_DIR
from openess_lite import cache as C
from openess_lite import evaluate as ev
from openess_lite.datasets.labels import class_names
from openess_lite.datasets.synthetic_split import split_path
from openess_lite.distill_data import load_distill_data
from openess_lite.experiments.annotation_free import TEACHER_ROWS
from openess_lite.models import load_model
from openess_lite.viz import prediction_gallery

# torch's default threads (every core): on a fresh clone the first build of the test split's teacher
# cache is most of this notebook's time, and it runs faster on more cores (the cache comes out bitwise
# the same)
SMALL = os.environ.get("OPENESS_CI_SMALL") == "1"
NAMES = list(class_names("synthetic"))
t_notebook = time.time()

# %% [markdown]
# ## 1 · The bundled model and the test split
#
# `data/synthetic/openess_voxel.pt` is the OpenESS event network (frame2voxel: voxel grids into an
# E2VID-like UNet), the first seed's OpenESS of the bundled 3-seed run (section 4b); the file beside
# it (`openess_voxel.md`) records the command and the test metrics it reached. The teacher cache of
# the test split gives the frames' pseudo-labels and the class text embeddings. It is the kit's own
# cache (`cache/`, keyed by the teachers, readouts and frame teacher the model was trained with): the
# first notebook or `openess reproduce` run that needs it builds it (the teachers' sliding-window
# readouts make that the slowest step of this notebook), every later one reuses it.

# %%
model, info = load_model(DATA_DIR / "openess_voxel.pt")
print("trained by:", info["run"].get("command"))
print("recorded test mIoU / acc:", round(info["metrics"]["miou"], 2), "/", round(info["metrics"]["acc"], 2))
text_role = info["text_role"]          # which teacher's text space the text head was trained into

test_file = split_path("test")
indices = list(range(0, 80, 2)) if SMALL else None   # None = the whole test split
params = C.CacheParams(**info["run"]["cache_params"])
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    cache_path = C.build_cache(test_file, None, params, indices=indices, progress=False)   # None: the kit's cache
test = load_distill_data(test_file, cache_path, info["model_config"].setting, progress=False)
print(len(test), "test samples; text embeddings", tuple(test.text_embeddings[text_role].shape))

# %% [markdown]
# ## 2 · Zero-shot prediction
#
# `model(x)` gives unit-length features in CLIP's text space, $(B, D, H, W)$. With the class text
# embeddings $t_c$ (unit length too), the prediction is $\hat y(p) = \arg\max_c \langle e(p), t_c\rangle$:
# one matrix product per pixel, `evaluate.predict_zero_shot`.

# %%
text = test.text_embeddings[text_role]
with torch.no_grad():
    feats = model(test.inputs[:2].float())
    pred = ev.predict_zero_shot(feats, text)
    # the same by hand: cosine similarity, argmax over classes
    cos = torch.einsum("bdhw,cd->bchw", torch.nn.functional.normalize(feats, dim=1),
                       torch.nn.functional.normalize(text, dim=1))
assert torch.equal(pred, cos.argmax(1))
print("features", tuple(feats.shape), "-> prediction", tuple(pred.shape))

# %% [markdown]
# ## 3 · The confusion matrix and its metrics
#
# `confusion_matrix(pred, target, C)[i, j]` counts the pixels of true class $i$ predicted as $j$
# (pixels labelled 255 are ignored). From it:
#
# * $\mathrm{IoU}_c = \dfrac{cm_{cc}}{\sum_j cm_{cj} + \sum_i cm_{ic} - cm_{cc}}$ (intersection over union of "is $c$" and "predicted $c$");
# * **mIoU** = mean IoU over the classes present in the target or the prediction. A class absent from
#   both has IoU $0/0$: it is reported as NaN and left out of the mean (a class that is predicted but
#   absent has IoU 0 and does count);
# * **pixel accuracy** = $\mathrm{trace}(cm) / \sum cm$.
#
# Everything in percent, like the paper.

# %%
pred_all = ev.predict(model, test, text)
cm = ev.confusion_matrix(pred_all, test.labels, len(NAMES))
ours = ev.metrics_from_confusion(cm)
print(f"OpenESS (events only): mIoU {ours['miou']:.2f}  acc {ours['acc']:.2f}")
if indices is None:   # on the whole test split the bundled file's record is reproduced (fp16 weights)
    assert abs(ours["miou"] - info["metrics"]["miou"]) < 1.0, (ours["miou"], info["metrics"]["miou"])
fig, ax = plt.subplots(figsize=(5.5, 4.5))
norm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
ax.imshow(norm, cmap="Blues"); ax.set_xticks(range(len(NAMES)), NAMES, rotation=90); ax.set_yticks(range(len(NAMES)), NAMES)
ax.set_xlabel("predicted"); ax.set_ylabel("true"); ax.set_title("confusion matrix (rows normalised)")
plt.show()


# %% [markdown]
# ### Exercise: mIoU from a confusion matrix
#
# Write `my_miou(cm)` returning `(miou, iou)` in percent from a `(C, C)` confusion matrix, with
# `iou[c] = nan` for a class that appears neither in the target nor in the prediction, and that
# class left out of the mean. The graded tests switch `evaluate.metrics_from_confusion` and
# `evaluate.segmentation_metrics` off while they run your function.

# %%
# EXERCISE: compute mIoU from a confusion matrix
def my_miou(cm):
    ### BEGIN SOLUTION
    cm = np.asarray(cm, dtype=float)
    tp = np.diag(cm)
    union = cm.sum(0) + cm.sum(1) - tp
    iou = np.full(len(cm), np.nan)
    iou[union > 0] = tp[union > 0] / union[union > 0] * 100
    return float(np.nanmean(iou)), iou
    ### END SOLUTION


# %%
# TEST: compute mIoU from a confusion matrix
# POINTS: 2
from openess_lite.assignments import assert_close
hand = np.array([[1, 0, 0, 0], [1, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]])   # class 3 never appears
m, iou = my_miou(hand)
assert abs(m - (50 + 200 / 3 + 100) / 3) < 1e-9 and np.isnan(iou[3])
m2, iou2 = my_miou(cm)
lib = ev.metrics_from_confusion(cm)
assert abs(m2 - lib["miou"]) < 1e-9
### BEGIN HIDDEN TESTS
from openess_lite.assignments import forbid
rng = np.random.default_rng(0)
matrices = []
for _ in range(5):
    c = rng.integers(0, 20, size=(6, 6))
    c[rng.integers(0, 6)] = 0; c[:, 2] = 0 if rng.random() < 0.5 else c[:, 2]
    matrices.append(c)
with forbid("openess_lite.evaluate.metrics_from_confusion", "openess_lite.evaluate.segmentation_metrics"):
    answers = [my_miou(c) for c in matrices + [cm, hand]]
for c, (mm, ii) in zip(matrices + [cm, hand], answers):
    lib = ev.metrics_from_confusion(c)
    assert abs(mm - lib["miou"]) < 1e-9, (mm, lib["miou"])
    assert_close(ii, np.array(lib["iou"]), atol=1e-9, equal_nan=True, what="your per-class IoU")
### END HIDDEN TESTS
print("my_miou agrees with evaluate.metrics_from_confusion")

# %% [markdown]
# ## 4 · The table, in the paper's layout
#
# The paper's Table 1 (annotation-free block) compares, without any label, pseudo-label baselines
# (MaskCLIP, FC-CLIP) with OpenESS. The kit's rows: a random-init network, the event network
# distilled from each teacher's pseudo-labels alone, OpenESS, and the teachers' own **frame**
# pseudo-labels on these test frames (what the teachers see with the RGB image; the event network
# never does). The baselines come from a full `openess reproduce` run: your own
# (`results/summary.json`) if you ran one, else the run bundled with the kit
# (`data/annotation_free/summary.json`, written by `openess reproduce --bundle`); the OpenESS row is
# the bundled model scored here. The paper's real-DSEC / DDD17 columns stand beside, from the kit's
# constants (`evaluate.PAPER_TABLE1_ANNOTATION_FREE`, copied from the paper's Table 1): different
# data, different models, so compare orderings, not values.

# %%
teachers_on_frames = {f"{r} pseudo-labels on frames (teacher)": m for r, m in ev.evaluate_pseudo_labels(test).items()}
results = {"openess": ours}
candidates = [DATA_DIR.parents[1] / "results" / "summary.json",         # your own `openess reproduce` run
              DATA_DIR.parent / "annotation_free" / "summary.json"]      # the run bundled with the kit
summary_file = next((f for f in candidates if f.exists()), None)
if summary_file is not None:   # the full job's numbers for the baselines (same test split)
    full = json.loads(summary_file.read_text())
    nan = lambda v: np.nan if v is None else v   # JSON stores NaN as null
    for m in ("random", "maskclip", "dense_teacher"):
        if m in full:
            results[m] = {"miou": nan(full[m]["miou"]), "acc": nan(full[m]["acc"]),
                          "iou": [nan(v) for v in full[m]["iou"]]}
    print(f"baselines from {summary_file.relative_to(DATA_DIR.parents[1])}")
    display(Markdown(ev.annotation_free_table(results, extra_rows=teachers_on_frames)))
else:
    print("No run to read the baselines from: neither results/summary.json (run `openess reproduce`) nor the\n"
          "bundled data/annotation_free/summary.json exists. Shown: OpenESS (the bundled model, scored above)\n"
          "and the teachers' frame pseudo-labels, beside the paper's numbers.")
    display(Markdown(ev.annotation_free_table(results, extra_rows=teachers_on_frames)))
# the paper's columns come from the kit's constants, not from this notebook
paper_row = ev.PAPER_TABLE1_ANNOTATION_FREE[ev.TABLE1_ROWS["openess"][1]]
print("paper, OpenESS:", {d: v.get("miou") for d, v in paper_row.items()})

# %% [markdown]
# ## 4b · Three seeds: which differences hold
#
# One training run is one draw: change the seed (initialisation, batch order, flips) and every
# number moves. The bundled run (`data/annotation_free/`, made by
# `openess reproduce --seeds 0 1 2 --frame-teachers ssl dense vit --bundle`) trained every method
# with seeds 0, 1 and 2. A difference OpenESS − baseline is **paired by seed** (the two runs of a
# seed share initialisation and batches): with the per-seed differences $d_s$, its 95 % interval is
# $\bar d \pm t_{0.975,\,n-1}\, s_d / \sqrt n$ (Student-t; $t_{0.975,2} = 4.30$ for three seeds).
# A claim holds when the whole interval lies on one side of 0. The cell recomputes every interval
# from the per-seed values with `scipy` and checks the file's.

# %%
BUNDLE = DATA_DIR.parent / "annotation_free"
seeds_run = json.loads((BUNDLE / "summary.json").read_text())
seeds_info = json.loads((BUNDLE / "run.json").read_text())
display(Markdown((BUNDLE / "table1_seeds.md").read_text()))


def paired_interval(ours, theirs, confidence=0.95):
    """Mean of the per-seed differences and its Student-t interval (by hand, with scipy's t quantile)."""
    d = np.asarray(ours) - np.asarray(theirs)
    half = stats.t.ppf(0.5 + confidence / 2, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    return d.mean(), d.mean() - half, d.mean() + half


seed_keys = [str(s) for s in seeds_run["seeds"]]
per_seed_miou = {m: [seeds_run[m]["per_seed"][s]["miou"] for s in seed_keys]
                 for m in ("random", "maskclip", "dense_teacher", "openess")}
intervals = {}
for base in ("dense_teacher", "maskclip", "random"):
    intervals[base] = paired_interval(per_seed_miou["openess"], per_seed_miou[base])
    stored = seeds_run["paired_differences"][f"openess-{base}"]
    assert np.allclose(intervals[base], (stored["mean"], stored["low"], stored["high"])), (base, stored)
    print(f"OpenESS - {base:>13}: {intervals[base][0]:+6.2f}  95 % interval [{intervals[base][1]:+.2f}, {intervals[base][2]:+.2f}]")

# %% [markdown]
# What the three seeds say:
#
# * OpenESS beats distilling the MaskCLIP pseudo-labels and the random network: both intervals lie
#   above 0.
# * With the self-supervised frame teacher (the paper's choice, the kit's default), OpenESS
#   **trails** distilling the dense teacher's pseudo-labels alone (T2E without F2E): that whole
#   interval lies below 0. This is the opposite of the paper's Table 1, and the kit reports it as
#   measured. Section 4c compares the frame teachers; notebook 08's Table 4 shows what F2E adds as
#   pre-training for linear probing and fine-tuning; `docs/annotation_free.md` discusses the
#   causes.
# * No seed of OpenESS reaches the frame pseudo-labels of the teacher whose pseudo-labels its T2E
#   distils (the dense teacher, scored on the RGB frames): the events-only network stays below its
#   teacher here, and neither does any other student: distilling the dense teacher's pseudo-labels
#   alone comes closest.

# %%
low, high = {b: v[1] for b, v in intervals.items()}, {b: v[2] for b, v in intervals.items()}
assert low["maskclip"] > 0 and low["random"] > 0, low
assert high["dense_teacher"] < 0, high                 # OpenESS below T2E alone, by the whole interval
own = seeds_info["configs"]["openess"]["pseudo_labels"]
own_frames = seeds_info["teacher_frame_pseudo_labels"][TEACHER_ROWS[own]]["miou"]
print(f"OpenESS per seed {np.round(per_seed_miou['openess'], 2)} vs its teacher ({own}) on frames: {own_frames:.2f}")
assert max(per_seed_miou["openess"]) < own_frames
# docs/annotation_free.md's wording: below T2E alone on every seed, and no student (T2E alone the closest) reaches the teacher's frames
assert all(o < d for o, d in zip(per_seed_miou["openess"], per_seed_miou["dense_teacher"]))
assert max(max(v) for v in per_seed_miou.values()) < own_frames
assert max(per_seed_miou, key=lambda m: np.mean(per_seed_miou[m])) == "dense_teacher"

# %% [markdown]
# ## 4c · Which frame features should F2E distil?
#
# The paper's experiments distil a frozen self-supervised frame network (DINO, MoCo v2 or SwAV)
# with F2E; its method section also allows CLIP's own image features. The bundled study trained
# OpenESS once per F2E frame teacher, with the same seeds: `ssl` (the kit's MoCo v2 encoder, the
# default), `dense` (the dense CLIP teacher's features, the space T2E also distils) and `vit` (the
# CLS-pooled CLIP teacher's MaskCLIP features). The baselines never read frame features, so every
# frame teacher is compared with the same baseline runs.

# %%
frame_study = json.loads((BUNDLE / "frame_teachers.json").read_text())
display(Markdown((BUNDLE / "frame_teachers.md").read_text()))
ref = frame_study["reference"]
by_teacher = {ft: e["openess"]["miou"] for ft, e in frame_study["frame_teachers"].items()}
print("OpenESS mIoU by F2E frame teacher:", {ft: round(v, 2) for ft, v in by_teacher.items()})
for ft, e in frame_study["frame_teachers"].items():    # the same paired intervals, recomputed
    d = e["differences"]["openess-dense_teacher"]
    assert np.allclose(paired_interval(e["openess"]["per_seed_miou"], per_seed_miou["dense_teacher"]),
                       (d["mean"], d["low"], d["high"]))

# %% [markdown]
# What the study says:
#
# * every frame teacher leaves OpenESS below T2E alone (the whole interval of OpenESS − dense-teacher
#   baseline lies below 0 for each): adding F2E costs zero-shot mIoU here, whatever it distils;
# * the cost is smallest with the dense CLIP teacher's features and largest with the
#   self-supervised encoder: F2E with `ssl` is below F2E with `dense` by the whole interval. A
#   plausible reading, not tested on its own: the dense teacher's features already lie in the space whose text embeddings T2E uses, so F2E pulls
#   the event features where T2E wants them; the self-supervised features organise the scene some
#   other way, and F2E pulls against T2E.

# %%
for ft, e in frame_study["frame_teachers"].items():
    assert e["differences"]["openess-dense_teacher"]["high"] < 0, ft
assert frame_study["frame_teachers"]["dense"]["differences"][f"openess({ref})-openess(dense)"]["high"] < 0
assert by_teacher["dense"] == max(by_teacher.values()) and by_teacher[ref] == min(by_teacher.values())

# %% [markdown]
# ## 4d · Does F2E's share of the loss explain it?
#
# OpenESS trains $L = L_{F2E} + \alpha\, L_{T2E}$ with $\alpha = 1$, the paper's equation and the
# official code's default. If F2E is the larger of the two terms, it shapes the small shared event
# network, and T2E, the part that carries the class names, is fitted less well than when it is
# trained alone. The bundled ablation (`data/annotation_free/loss_balance.json`, made by
# `openess loss-balance`) tests this without touching the test split:
# OpenESS at $\alpha$ = 1, 3 and 10 and T2E alone, 3 seeds each, trained on the train split minus its
# last sequences and scored zero-shot on those held-out sequences. Each run also records its loss
# terms (means over its first and last 50 steps). The $\alpha$ with the best hold-out mean is then
# trained on the whole train split and measured on test, beside $\alpha = 1$ trained again the same way.

# %%
balance = json.loads((BUNDLE / "loss_balance.json").read_text())
hold, cells = balance["summary"]["holdout"], balance["cells"]
alphas = [float(a) for a in hold["openess"]]
t2e_alone_loss = np.mean([cells[f"holdout/dense_teacher/s{s}"]["loss_terms"]["last"]["t2e"] for s in balance["seeds"]])
print(f"{'':>12} | hold-out mIoU (mean ± std) | F2E loss, last 50 steps | T2E loss, last 50 steps")
for a, row in hold["openess"].items():
    print(f"{'alpha ' + a:>12} | {row['mean']:6.2f} ± {row['std']:.2f}{'':14} | {row['f2e_last']:6.2f}{'':17} | {row['t2e_last']:6.2f}")
print(f"{'T2E alone':>12} | {hold['t2e_alone']['mean']:6.2f} ± {hold['t2e_alone']['std']:.2f}{'':14} | {'-':>6}{'':17} | {t2e_alone_loss:6.2f}")

fig, ax = plt.subplots(1, 2, figsize=(10, 3.2))
means = [hold["openess"][f"{a:g}"]["mean"] for a in alphas]
ax[0].errorbar(alphas, means, yerr=[hold["openess"][f"{a:g}"]["std"] for a in alphas], marker="o", capsize=3,
               label="OpenESS (mean ± std of 3 seeds)")
ax[0].axhline(hold["t2e_alone"]["mean"], color="k", ls="--", label="T2E alone")
ax[0].set(xscale="log", xlabel="alpha (weight of T2E)", ylabel="hold-out mIoU (%)", title="zero-shot, hold-out")
ax[0].legend(fontsize=8)
ax[1].plot(alphas, [hold["openess"][f"{a:g}"]["f2e_last"] for a in alphas], "o-", label="F2E term")
ax[1].plot(alphas, [hold["openess"][f"{a:g}"]["t2e_last"] for a in alphas], "s-", label="T2E term (unweighted)")
ax[1].axhline(t2e_alone_loss, color="k", ls="--", label="T2E alone's T2E")
ax[1].set(xscale="log", xlabel="alpha", ylabel="loss, last 50 steps", title="what each run fitted")
ax[1].legend(fontsize=8)
plt.tight_layout(); plt.show()

# %% [markdown]
# What the ablation says (each statement is asserted below):
#
# * at the faithful $\alpha = 1$, F2E is the larger term at the end of training, and T2E ends *less*
#   well fitted than when it is trained alone: F2E takes part of the small network's capacity;
# * the hold-out mIoU rises with every step of $\alpha$, and the hold-out chooses the largest weight
#   of the grid, its edge;
# * on test that choice scores far above OpenESS at $\alpha = 1$ (the whole interval above 0) and the
#   same as T2E alone (the interval contains 0). Giving T2E its share back closes the gap; it does not
#   turn it into a gain. In this world F2E adds nothing to *zero-shot* mIoU at any weight tried;
#   notebook 08 asks what it adds as pre-training;
# * $\alpha = 1$ trained again reproduces the bundled run within a fraction of a point on every seed,
#   so the comparison is like for like. The kit's default stays the faithful $\alpha = 1$.

# %%
test_part = balance["summary"]["test"]
chosen = balance["summary"]["chosen_alpha"]
d_alpha1, d_t2e = test_part["chosen_minus_alpha1"], test_part["chosen_minus_t2e_alone"]
print(f"hold-out chooses alpha = {chosen:g}; on test {test_part['chosen']['mean']:.2f} mIoU: "
      f"{d_alpha1['mean']:+.2f} [{d_alpha1['low']:+.2f}, {d_alpha1['high']:+.2f}] vs alpha = 1, "
      f"{d_t2e['mean']:+.2f} [{d_t2e['low']:+.2f}, {d_t2e['high']:+.2f}] vs T2E alone")
one = hold["openess"]["1"]
assert one["f2e_last"] > one["t2e_last"] and one["t2e_last"] > t2e_alone_loss
assert all(b > a for a, b in zip(means, means[1:])), means            # rises with alpha
assert chosen == max(alphas) == alphas[int(np.argmax(means))]
assert max(means) < hold["t2e_alone"]["mean"]                    # no weight tried passes T2E alone on the hold-out
for d, other in ((d_alpha1, test_part["alpha1"]), (d_t2e, test_part["bundled_t2e_alone"])):   # recomputed by hand
    assert np.allclose(paired_interval(test_part["chosen"]["miou"], other), (d["mean"], d["low"], d["high"]))
assert d_alpha1["low"] > 0 and d_t2e["low"] < 0 < d_t2e["high"]
assert test_part["alpha1_minus_bundled_max_abs"] < 0.5

# %% [markdown]
# ## 5 · Per class: the event network against its teacher
#
# The paper's point is that the event branch alone suffices at inference. Per class, how does the
# event network (which never sees the frame) compare with the pseudo-labels its teacher makes from
# the frame? Where they differ, look at the class: thin or small things (poles, signs, people)
# suffer from the coarse teacher features on one side and from sparse events on the other.
#
# **Predict, then check.** Before running the next cell, write down two classes on which you expect
# the events-only network to beat its teacher's frame pseudo-labels and two on which you expect it
# to lose, with one sentence of reasoning.

# %% [markdown]
# <!-- ANSWER: predict the per-class comparison -->
# <!-- POINTS: 1 -->
# ### BEGIN SOLUTION
# Beat: large classes such as road and background (sky). The student is trained on many frames,
# so it averages out the teacher's frame-by-frame noise on big regions, and it predicts at full
# event resolution where the teacher's features are coarse. Lose: thin classes such as pole and
# traffic sign: the teacher's pseudo-labels rarely get them right, so there is little correct
# signal to distil, and a thin static object sends few events.
# ### END SOLUTION

# %%
teacher_iou = np.nan_to_num(np.array(ev.evaluate_pseudo_labels(test)[text_role]["iou"], float))
event_iou = np.nan_to_num(np.array(ours["iou"], float))
x = np.arange(len(NAMES))
fig, ax = plt.subplots(figsize=(10, 3))
ax.bar(x - 0.2, teacher_iou, 0.4, label=f"{text_role} frame pseudo-labels (teacher)")
ax.bar(x + 0.2, event_iou, 0.4, label="OpenESS, events only")
ax.set_xticks(x, NAMES, rotation=30); ax.set_ylabel("IoU (%)"); ax.legend()
plt.show()
display(Markdown(ev.per_class_table({"openess": ours}, NAMES, extra_rows=teachers_on_frames)))
better = [n for n, a, b in zip(NAMES, event_iou, teacher_iou) if a > b]
print("classes where the event network beats its teacher's frame pseudo-labels:", better or "none")
# the claim above: thin things are where the events-only network is weakest
thin = [NAMES.index(n) for n in ("pole", "traffic-sign")]
large = [NAMES.index(n) for n in ("road", "background")]
assert event_iou[thin].max() < event_iou[large].min(), (event_iou[thin], event_iou[large])

# %% [markdown]
# ## 6 · Predictions beside the ground truth and the teachers
#
# Rows are test samples; the first columns are what the event network gets (the events) and what
# it is scored against; then the teachers' frame pseudo-labels, then its own answer.

# %%
idx = np.linspace(0, len(test) - 1, 3).round().astype(int)
sub = test.subset(idx)
from openess_lite.datasets.samples import SampleFile
frames = SampleFile(test_file).frames()[np.asarray(C.TeacherCache(cache_path).indices)[idx]]
columns = {"frame": frames, "events": sub.inputs, "ground truth": sub.labels.numpy(),
           "MaskCLIP frame PL": sub.pseudo_labels["maskclip"].numpy(),
           "dense-teacher frame PL": sub.pseudo_labels["dense_teacher"].numpy(),
           "OpenESS (events only)": pred_all[torch.as_tensor(idx)].numpy()}
fig = prediction_gallery(columns)
plt.show()
print(f"notebook compute: {time.time() - t_notebook:.0f} s")

# %% [markdown]
# ## What to try next
#
# * Run `openess reproduce --quick` and re-run this notebook: section 4 then shows the baselines
#   of your own run (`results/summary.json`) instead of the bundled run's.
# * Swap the text embeddings: evaluate the same model against the *other* teacher's text space
#   (`test.text_embeddings['maskclip']`). The text head was trained into one space: what happens?
# * Notebook 09 types arbitrary prompts ("red car", "vehicle") against the same features.
# * Extend section 4d's grid past its edge (`openess loss-balance --alphas 10 30
#   100 --out results/lb_wide`): does OpenESS ever pass T2E alone, or does it only approach it?
# * Compute the metrics on DDD17's 6 classes by merging classes of the confusion matrix
#   (`datasets.labels.DSEC11_TO_DDD17`): which merged classes gain the most?
