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
# # 00 · A tour of openess-lite
#
# **OpenESS** (Kong et al., *Event-based Semantic Scene Understanding with Open Vocabularies*,
# CVPR 2024) teaches an **event camera** network to segment a scene into *any* classes you can
# name in words, without a single human label on the events. It borrows the knowledge of
# **CLIP**, which already links images and text, through the RGB frames recorded next to the
# events, and then throws the frames (and CLIP's image half) away: at test time the event
# network alone answers text prompts.
#
# This notebook is the map. It computes almost nothing; it shows one sample of the bundled data,
# the path that sample takes through the method, where each step lives in `openess_lite/`, and
# which notebook teaches it.
#
# **What you will learn**
# 1. what one training sample holds: an event window, the aligned RGB frame, a label map;
# 2. the data flow of OpenESS, from frames and events to open-vocabulary segmentation;
# 3. where each piece lives in the library, and the order in which the notebooks teach them;
# 4. how an instructor turns the notebooks into graded assignments.

# %% [markdown]
# ## 1 · The data flow, in one picture
#
# ```
# frames (RGB, aligned) ──┬─> CLIP image encoder, densified (MaskCLIP) ──> per-pixel CLIP features / pseudo-labels
#                         ├─> superpixels (SLIC / SAM) ─────────────────> superpixel id map
#                         └─> frozen frame teacher ─────────────────────> frame features
# raw events (x,y,t,p) ──> encoding (voxel | recon | spike) ──> event network ──> event features (D x H x W)
#                                                                         │
#       F2E(event feats, frame feats, superpixels)  +  alpha * T2E(event feats, CLIP text embeddings, pseudo-labels)
#                                                                         │
# inference: event network only ──> features · text embeddings ──> open-vocabulary segmentation ──> mIoU / Acc
# ```
#
# Read it as two streams that meet in the losses.
#
# * **The teacher side (frames, computed once).** CLIP sees the RGB frame. Real CLIP gives one
#   vector per *image*; MaskCLIP's trick turns it into one vector per *patch* ("densified"), whose
#   nearest class text embedding is a **pseudo-label** per pixel. SLIC cuts the frame into
#   **superpixels**, regions that are probably one object. A frozen frame network gives
#   **frame features**. All of this is cached on disk, so training pays for the teachers once.
# * **The student side (events, trained).** The events are turned into a tensor, an
#   **encoding** (a voxel grid, a reconstructed intensity image, or spike trains), and an
#   **event network** maps it to a feature vector per pixel.
# * **The losses.** **F2E** (frame-to-event) is a contrastive loss over superpixels: the mean event
#   feature inside a superpixel should match the mean frame feature inside the same superpixel,
#   and not the others. **T2E** (text-to-event) asks each event feature to classify like the CLIP
#   pseudo-label, against the CLIP *text* embeddings of the class names.
# * **Inference.** Only the event network runs; each pixel takes the class whose text embedding
#   is closest to its feature. New prompt, new class: no retraining.

# %% [markdown]
# ## 2 · One sample of the bundled data
#
# Every split the kit uses (the bundled synthetic world, or a subsample of real DSEC-Semantic /
# DDD17-Seg) is one HDF5 *sample file*. A sample is an event window that **ends** at a labelled
# frame, that frame aligned with the event camera, and its label map (ids of the 11
# DSEC-Semantic classes; 255 = ignore).

# %%
# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np

from openess_lite import events as E
from openess_lite.datasets.labels import DSEC11_NAMES, IGNORE_INDEX, colorize
from openess_lite.datasets.samples import SampleFile
from openess_lite.datasets.synthetic import split_path

test_split = SampleFile(split_path("test"))
sample = test_split[0]
ev, frame, labels = sample["events"], sample["frame"], sample["labels"]
H, W = test_split.height, test_split.width
print(f"{len(test_split)} samples of {H} x {W} pixels in {split_path('test').name}")
print(f"sample 0: {len(ev):,} events over {(ev['t'][-1] - ev['t'][0]) / 1000:.1f} ms, "
      f"frame {frame.shape} {frame.dtype}, labels {labels.shape} {labels.dtype}")

# the claims of the prose above, checked
assert ev.dtype == E.EVENT_DTYPE and np.all(np.diff(ev["t"]) >= 0)     # events sorted by time
assert ev["t"][-1] < sample["timestamp_us"]                            # the window ends at the label
assert frame.shape == (H, W, 3) and labels.shape == (H, W)              # frame aligned with events
assert set(np.unique(labels)) <= set(range(len(DSEC11_NAMES))) | {IGNORE_INDEX}

# %%
fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
for ax, image, title in zip(axes, [frame, colorize(labels), E.event_frame_rgb(ev, H, W)],
                            ["RGB frame (teacher side)", "labels (evaluation only)",
                             "events (student side): red ON, blue OFF"]):
    ax.imshow(image)
    ax.set_title(title, fontsize=10)
    ax.axis("off")
plt.tight_layout()
plt.show()
present = [DSEC11_NAMES[c] for c in np.unique(labels) if c != IGNORE_INDEX]
print("classes in this sample:", ", ".join(present))

# %% [markdown]
# The labels are **never used for training** in OpenESS's annotation-free setting: they only
# measure the result. Everything the event network learns comes from CLIP through the frame.
#
# ## 3 · The first step of each stream
#
# The teacher side starts by cutting the frame into superpixels; the student side starts by
# encoding the events. Here is each first step on this sample (notebooks 04 and 02 explain them).
# The voxel grid spreads each event's polarity $p_i = \pm 1$ over the two time bins nearest to
# $t_i^* = (B-1)(t_i - t_0)/\Delta T$ with weights $\max(0, 1 - |b - t_i^*|)$, which add up to 1,
# so the whole grid sums to the net polarity of the window.

# %%
from skimage.segmentation import mark_boundaries

from openess_lite.encodings import voxel_grid
from openess_lite.superpixels import slic

superpixels = slic(frame, "dsec")
num_bins = 5
grid = voxel_grid(ev, num_bins, H, W, backend="numpy")   # numpy: no numba compile for one window
print(f"{superpixels.max() + 1} superpixels; voxel grid {tuple(grid.shape)}")

assert superpixels.shape == (H, W)
assert set(np.unique(superpixels)) == set(range(superpixels.max() + 1))   # every pixel in one region
assert tuple(grid.shape) == (num_bins, H, W)
assert abs(float(grid.sum()) - float(ev["p"].sum())) < 1e-3 * len(ev)     # weights add up to 1

fig, axes = plt.subplots(1, 1 + num_bins, figsize=(15, 2.4))
axes[0].imshow(mark_boundaries(frame, superpixels))
axes[0].set_title("SLIC superpixels", fontsize=9)
nonzero = grid[grid != 0].abs()
limit = float(nonzero.quantile(0.99)) if len(nonzero) else 1.0   # saturate the rare hot pixels
for b in range(num_bins):
    axes[1 + b].imshow(grid[b].numpy(), cmap="seismic", vmin=-limit, vmax=limit)
    axes[1 + b].set_title(f"voxel bin {b}", fontsize=9)
for ax in axes:
    ax.axis("off")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 4 · Where each piece lives
#
# | step of the data flow | module of `openess_lite/` |
# |---|---|
# | the event array: dtype, validation, slicing by time / count | `events.py` |
# | frames → events: an ESIM-style simulator; the procedural driving world | `simulate.py`, `synthetic/` |
# | sample files; the synthetic split, DSEC-Semantic, DDD17-Seg; class names | `datasets/` |
# | events → encoding: voxel grid, reconstruction, spikes | `encodings/` |
# | frames → CLIP, densified (MaskCLIP); prompts; the bundled tiny teachers | `clip/` |
# | frames → superpixels; superevents | `superpixels.py` |
# | encoding → event network; projection heads; E2VID, ReconNet, LIF; `load_model` | `models/` |
# | F2E and T2E | `losses.py` |
# | teacher outputs computed once per split | `cache.py` |
# | distillation and its annotation-free baselines | `train.py` |
# | the experiments: annotation-free run, label budgets, linear probing, ablations | `experiments/` |
# | how the bundled weights were trained (teachers, ReconNet), run by command | `recipes/` |
# | confusion matrix, mIoU, accuracy, zero-shot prediction by text | `evaluate.py` |
# | the main job end to end (`openess reproduce`) | `reproduce.py` |
# | plots and the prompt playground | `viz.py`, `widgets.py` |
# | the `openess` command; assignments and their autograder | `cli.py`, `assignments.py`, `grade.py` |
#
# The cell below reads the package and the notebooks themselves, so this map cannot silently go
# stale: it checks that every module of the table exists, and prints each module's own one-line
# summary with the notebooks that use it.

# %%
import ast
import re

import nbformat

import openess_lite
from openess_lite.assignments import default_notebook_dir

in_table = ["events.py", "simulate.py", "synthetic", "datasets", "encodings", "clip",
            "superpixels.py", "models", "losses.py", "cache.py", "train.py", "experiments",
            "recipes", "evaluate.py", "reproduce.py", "viz.py", "widgets.py", "cli.py", "assignments.py",
            "grade.py"]
missing = [name for name in in_table if not (openess_lite.PACKAGE_DIR / name).exists()]
assert not missing, f"the table names modules that do not exist: {missing}"


def summary(name):
    # the first line of a module's docstring, read without importing the module
    path = openess_lite.PACKAGE_DIR / name
    path = path / "__init__.py" if path.is_dir() else path
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def modules_used(path):
    # top-level openess_lite modules a notebook imports or calls: openess_lite.x... or
    # "from openess_lite import x, y"
    code = "\n".join(c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code")
    used = set(re.findall(r"openess_lite\.(\w+)", code))
    for names in re.findall(r"from openess_lite import ([\w ,]+)", code):
        used |= {n.split()[0] for n in names.split(",") if n.strip()}
    return used


notebooks = sorted(default_notebook_dir().glob("[0-9][0-9]*.ipynb"))
used_by = {path.name.split("_")[0]: modules_used(path) for path in notebooks}
print(f"{'module':<15} {'used in notebooks':<28} what it is")
for name in in_table:
    stem = name.removesuffix(".py")
    users = [number for number, used in used_by.items() if stem in used]
    print(f"{name:<15} {' '.join(users) or '-':<28} {summary(name) or '(no docstring yet)'}")

# %% [markdown]
# ## 5 · The notebooks, in teaching order
#
# One idea per notebook. Each opens with what you will learn, explains the paper's equations next
# to the code that implements them, checks its claims with `assert`, and ends with what to try
# next. From 01 on, each has at least one **exercise**. The list below is read from the
# `notebooks/` folder.

# %%
from openess_lite.assignments import find_exercises

for path in notebooks:
    nb = nbformat.read(path, as_version=4)
    title = next((c.source.splitlines()[0].lstrip("# ") for c in nb.cells
                  if c.cell_type == "markdown" and c.source.strip()), path.stem)
    exercises = find_exercises(nb, path.name)
    print(f"{title}\n    exercises: {'; '.join(e.name for e in exercises) or '-'}")
    # the claim above: every notebook from 01 on has an exercise
    assert exercises or path.name.startswith("00_"), f"{path.name} has no exercise"
assert any(path.name.startswith("00_tour") for path in notebooks)

# %% [markdown]
# ## 6 · For instructors: assignments and grading
#
# An exercise is a code cell that starts with `# EXERCISE: <name>` and holds its solution between
# `### BEGIN SOLUTION` and `### END SOLUTION`; the test cell after it starts with
# `# TEST: <name>` and ends with hidden asserts between `### BEGIN HIDDEN TESTS` and
# `### END HIDDEN TESTS` (nbgrader's markers). Two commands do the rest, without nbgrader:
#
# ```bash
# openess assignments --out course/            # course/student/, course/solutions/, course/manifest.json
# openess grade alice/03_*.ipynb --solutions course/solutions --timeout 120
# ```
#
# The grader runs a submission headless with the hidden tests put back and prints a score per
# exercise; an exercise whose cell raises, hangs past the time limit or whose test cell was
# deleted scores zero, with the reason. Here is what a student sees of one exercise:

# %%
from openess_lite.assignments import student_version

lessons = [(p, nbformat.read(p, as_version=4)) for p in notebooks if not p.name.startswith("00_")]
path, nb = next((p, nb) for p, nb in lessons if find_exercises(nb, p.name))
exercise = find_exercises(nb, path.name)[0]
student = student_version(nb, path.name)
print(f"--- {path.name}, cell {exercise.exercise_cell}, as the student gets it ---")
print(student.cells[exercise.exercise_cell].source)

assert "raise NotImplementedError()" in student.cells[exercise.exercise_cell].source
assert "### BEGIN HIDDEN TESTS" not in student.cells[exercise.test_cell].source

# %% [markdown]
# ## What to try next
#
# * Look at another sample: change `test_split[0]` to `test_split[7]`; or at the training split,
#   `split_path("train")`.
# * Change `"dsec"` in `slic(frame, "dsec")` (100 superpixels) to `"ddd17"` (25): the F2E loss
#   contrasts fewer, larger regions.
# * Change `num_bins`: with one bin the voxel grid forgets *when* events happened.
# * Then open **01**, where events come from: a simulator that turns brightness changes into
#   events, and the slicing every later notebook relies on.
