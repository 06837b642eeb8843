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
# # 08 · Annotation-efficient learning: what the distilled features are worth with few labels
#
# OpenESS pre-trains an event network without a single label (notebook 06). The paper's second
# result asks what that pre-training is worth once *some* labels exist, with two protocols:
#
# * **linear probing** (LP): freeze the network, train only a point-wise linear classifier on its
#   features with *all* labels. It measures how much of the segmentation is already linearly
#   readable from the pre-trained features;
# * **fine-tuning under a label budget**: train the whole network with only 1 %, 5 %, 10 % or 20 %
#   of the training samples labelled (the *first* samples of each sequence, as in the paper), and
#   with all of them (full supervision).
#
# Each starts from one of four initialisations: random weights, the two annotation-free baselines
# (distilling MaskCLIP's or the dense teacher's pseudo-labels) and OpenESS pre-training.
#
# **What you will learn**
#
# 1. the paper's label-budget protocol, and a pitfall when sequences are short (exercise: write the mask);
# 2. linear probing, run live: a random network against OpenESS pre-training;
# 3. one fine-tuning run under a budget, live;
# 4. the whole study in the paper's layouts (its Table 3: LP and budgets; its Table 4: F2E only /
#    T2E only / both, for the three event representations; and the superpixel-count figure),
#    loaded from `results/` of a previous `python -m openess_lite.experiments` run, or recomputed
#    here at a tiny size.

# %%
# %matplotlib inline
import json
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch
from IPython.display import Markdown, display

import openess_lite
from openess_lite import experiments as P
from openess_lite import train as T
from openess_lite import viz
from openess_lite.datasets.splits import sequence_indices
from openess_lite.datasets.synthetic import split_path

torch.set_num_threads(2)
SMALL = os.environ.get("OPENESS_CI_SMALL") == "1"
TRAIN_SEQUENCES = 8 if SMALL else 10        # 4 samples each
TEST_SEQUENCES = 4 if SMALL else 5

train_file, test_file = split_path("train"), split_path("test")
tr = P.labelled_data(train_file, "frame2voxel", indices=sequence_indices(train_file, TRAIN_SEQUENCES))
te = P.labelled_data(test_file, "frame2voxel", indices=sequence_indices(test_file, TEST_SEQUENCES))
print(f"train: {len(tr)} samples from {len(torch.unique(tr.sequence))} sequences; test: {len(te)} samples")

pre = P.openess_model(setting="frame2voxel")    # the bundled distilled network, or a tiny run
print("OpenESS pre-training:", pre["source"])
BUNDLED = pre["source"] == "bundled"
ARCH = {"feat_dim": pre["config"].feat_dim, "network_kwargs": pre["config"].network_kwargs}

# %% [markdown]
# ## 1 · The label budget
#
# The paper labels the first samples of each sequence and leaves the rest unlabelled. With long
# sequences (DSEC's run to hundreds of frames) "the first 1 % of each sequence" is a clear rule.
# The kit's synthetic sequences have only **4 samples each**, and rounding up per sequence
# (at least one sample each) would turn every budget up to 25 % into 25 %; the kit's mask
# (`datasets.splits.budget_mask`, also `experiments.budget_mask`) counts the budget exactly:

# %%
seq = tr.sequence
sizes = torch.bincount(seq)[torch.unique(seq)]        # samples per sequence (4 each here)
rounded_up = {}
for f in (0.01, 0.05, 0.10, 0.20):
    rounded_up[f] = sum(max(1, int(np.ceil(f * int(n)))) for n in sizes)   # at least one per sequence
    print(f"{f:>5.0%}: per-sequence rounding would label {rounded_up[f]:3d} samples, "
          f"the exact budget {int(P.budget_mask(seq, f).sum()):3d} of {len(seq)}")
assert rounded_up[0.01] == rounded_up[0.20]            # rounding up per sequence: 1 % labels as much as 20 %
assert int(P.budget_mask(seq, 0.01).sum()) < int(P.budget_mask(seq, 0.20).sum())


# %% [markdown]
# ### Exercise: write the label-budget mask
#
# Keep the budget exact: label $k = \max(1, \mathrm{round}(f N))$ samples, and keep the paper's
# rule "first samples first": a sample's *rank* is its position inside its sequence; label all
# rank-0 samples before any rank-1 sample, and so on. When a rank does not fit entirely, take its
# samples evenly spread over the sequences (`np.linspace(0, n - 1, k_left).round()`).

# %%
# EXERCISE: label-budget mask
def my_budget_mask(sequence, fraction):
    '''sequence: (N,) LongTensor of sequence ids in file order; fraction in (0, 1].
    Returns an (N,) BoolTensor with exactly max(1, round(fraction * N)) True entries.'''
    ### BEGIN SOLUTION
    n = len(sequence)
    k = max(1, int(round(fraction * n)))
    rank = torch.zeros(n, dtype=torch.long)
    for s in torch.unique(sequence):
        idx = torch.nonzero(sequence == s).squeeze(1)
        rank[idx] = torch.arange(len(idx))
    keep = torch.zeros(n, dtype=torch.bool)
    for r in range(int(rank.max()) + 1):
        group = torch.nonzero(rank == r).squeeze(1)
        left = k - int(keep.sum())
        if left >= len(group):
            keep[group] = True
        else:
            keep[group[np.round(np.linspace(0, len(group) - 1, left)).astype(int)]] = True
        if int(keep.sum()) == k:
            break
    return keep
    ### END SOLUTION


# %%
# TEST: label-budget mask
for f in (0.01, 0.05, 0.10, 0.20, 1.0):
    mine = my_budget_mask(tr.sequence, f)
    assert mine.dtype == torch.bool and mine.shape == tr.sequence.shape
    assert torch.equal(mine, P.budget_mask(tr.sequence, f)), f
### BEGIN HIDDEN TESTS
uneven = torch.tensor([0, 0, 0, 1, 2, 2, 2, 2, 2, 3])
for f in (0.1, 0.3, 0.45, 0.7, 0.95):
    assert torch.equal(my_budget_mask(uneven, f), P.budget_mask(uneven, f)), f
### END HIDDEN TESTS
print("your mask matches datasets.splits.budget_mask")

# %% [markdown]
# ## 2 · Linear probing, live
#
# The probe is a point-wise linear map on the frozen features $f_{evt}(x, y) \in \mathbb{R}^D$,
# $$\hat y(x, y) = \arg\max_c\ \big(W f_{evt}(x, y) + b\big)_c,\qquad
# \min_{W, b}\ \sum_{(x, y)\ \text{labelled}} \mathrm{CE}\big(W f_{evt}(x, y) + b,\ y(x, y)\big),$$
# a multinomial logistic regression over pixels (`P.fit_linear_head`: features standardised per
# channel, so a random network's features get a fair probe, then folded back into $W, b$). It is
# the model's own `classifier` head, a 1×1 convolution, so evaluation is the usual `train.predict`.

# %%
N_PIXELS = 15_000 if SMALL else 20_000
random_net = P.random_model("frame2voxel", tr, seed=0, **ARCH)
lp = {"Random init.": P.linear_probe(random_net, tr, te, n_pixels=N_PIXELS, steps=150),
      "OpenESS": P.linear_probe(pre["model"], tr, te, n_pixels=N_PIXELS, steps=150)}
for name, m in lp.items():
    print(f"linear probing, {name:>12}: mIoU {m['miou']:5.1f}   acc {m['acc']:5.1f}")
viz.plot_per_class(lp, tr.class_names, title="linear probing: per-class IoU on the test samples")
plt.show()
for m in lp.values():
    assert 0 <= m["miou"] <= 100 and len(m["iou"]) == tr.num_classes

# %% [markdown]
# The probe of the frozen random network is the floor: whatever its random convolutions happen to
# make linearly separable. The question is how far above it the distilled features are.

# %%
gap = lp["OpenESS"]["miou"] - lp["Random init."]["miou"]
print(f"OpenESS pre-training - random init. under linear probing: {gap:+.1f} mIoU points")
if BUNDLED:
    assert gap > 0, "measured with the bundled model: pre-training must help the probe"

# %% [markdown]
# ## 3 · One fine-tuning run under a budget, live
#
# Now the whole network trains (`train.train` with `method="supervised"` and `init_from` the
# pre-training checkpoint), on the budget's labelled samples only, with cross-entropy through the
# same linear head. A few steps only here; `python -m openess_lite.experiments` runs the full grid.

# %%
BUDGET, STEPS = 0.05, (6 if SMALL else 8)
ft = {"Random init.": P.finetune(None, tr, te, BUDGET, steps=STEPS, batch_size=4, progress=False, **ARCH),
      "OpenESS": P.finetune(pre["checkpoint"], tr, te, BUDGET, steps=STEPS, batch_size=4, progress=False)}
for name, m in ft.items():
    print(f"fine-tuned on {m['labelled']} labelled samples ({BUDGET:.0%}), {name:>12}: mIoU {m['miou']:5.1f}")
assert ft["OpenESS"]["labelled"] == int(P.budget_mask(tr.sequence, BUDGET).sum())

# %% [markdown]
# ## 4 · The whole study, in the paper's layouts
#
# `python -m openess_lite.experiments` (the lead's `openess reproduce --protocol efficient`) runs every
# initialisation under LP, every budget and full supervision, the ablation for the three event
# representations, and the superpixel study; it writes `results/efficient.json` and the tables.
# Here we load that file when a previous run left it; otherwise a tiny version runs now (one
# fine-tuning run from random weights, no pre-training: the layout is right, the numbers mean nothing).

# %%
root = Path(openess_lite.__file__).resolve().parents[1]
candidates = [root / "results" / "efficient.json", openess_lite.DATA_DIR / "efficient_results.json"]
found = [p for p in candidates if p.exists()]
if found:
    study = P.load_efficient(found[0])
    print("loaded", found[0], "| pre-training steps:", study["config"]["pretrain_steps"],
          "| train / test samples:", study["num_train"], "/", study["num_test"])
else:
    import tempfile
    # no previous run: the smallest study that still fills the layout (no pre-training: the random
    # initialisation at one budget); the full grid takes `python -m openess_lite.experiments`
    tiny = P.EfficientConfig(settings=("frame2voxel",), finetune_steps=3, budgets=(0.05,), full=False,
                             inits=("random",), parts=("budgets",), train_sequences=4, test_sequences=2,
                             train_overrides=dict(batch_size=4))
    study = P.run_efficient(Path(tempfile.mkdtemp()) / "results", config=tiny, progress=False)
    print("no previous run found: recomputed at a tiny size")
assert P.check_targets(study) == study["targets"]          # the stored verdicts follow from the numbers

# %%
display(Markdown(P.table3_markdown(study)))
fig, ax = plt.subplots(figsize=(5.5, 3.6))
P.plot_budgets(study, ax)
plt.show()

# %%
if study.get("ablation"):
    display(Markdown(P.table4_markdown(study)))
if study.get("superpixels"):
    display(Markdown(P.superpixel_markdown(study)))
for name, t in study["targets"].items():
    print(f"{name:>34}: {'met' if t['met'] else 'NOT met'}  "
          + ", ".join(f"{k} {v:.1f}" for k, v in t.items() if isinstance(v, float)))

# %% [markdown]
# Reading the tables: compare *orderings*, not absolute values, with the paper (real DSEC with
# full-size CLIP models against a synthetic world with tiny teachers and CPU-sized runs). The
# README reports the kit's measured run, per class too, and which targets it met.
#
# ## What to try next
#
# * Run the grid yourself: `python -m openess_lite.experiments --quick` (minutes), then without
#   `--quick`; `--parts budgets` reruns only the fine-tuning and keeps the rest.
# * Probe a network distilled with F2E only (`method="f2e_only"` in `train.TrainConfig`): which
#   classes does the text-free objective separate, and which need T2E?
# * Fine-tune with more steps at 1 %: does the pre-training advantage shrink as the budget grows,
#   as in the paper's curves?
# * Notebook 09: the same features, queried with free text prompts.
