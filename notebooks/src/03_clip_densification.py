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
# # 03 · CLIP, prompts and MaskCLIP: from an image-level model to per-pixel labels
#
# OpenESS never sees a human label during pre-training. Its supervision comes from CLIP: CLIP looks
# at the RGB frame, and its opinion, pixel by pixel, becomes the *pseudo-label* the event network
# learns from (the T2E loss), while the same text embeddings later turn the event network's
# features into an open-vocabulary segmentation. But CLIP embeds *whole images*. This notebook is
# about the step in between: **densification**.
#
# The kit cannot download OpenAI's CLIP, so it ships two tiny CLIPs of its own, trained here on the
# synthetic world from *captions only* (see the appendix and `data/synthetic/TEACHER_CARD.md`).
# They mirror the paper's two routes: `openess-synthetic-vit` pools its class token like real CLIP
# and needs MaskCLIP; `openess-synthetic-dense` averages its patch tokens, a dense-friendly tower
# (the kit's stand-in for FC-CLIP's frozen convolutional CLIP).
#
# **What you will learn**
#
# 1. CLIP in one page: two encoders, one space, cosine similarity; zero-shot classification;
# 2. class embeddings from prompt *vocabularies* and *templates* (the paper's appendix tables);
# 3. why the raw patch tokens of a CLS-pooled CLIP are poor dense features, and why an
#    average-pooled tower's are not;
# 4. the MaskCLIP trick, next to its code, and then you write it (exercise);
# 5. similarity maps for coarse, fine-grained and adjective prompts (the paper's teaser);
# 6. frame pseudo-labels beside the ground truth, with their mIoU against a location prior.

# %%
# %matplotlib inline
import os
import time

import matplotlib.pyplot as plt
import numpy as np
import torch
import torch.nn.functional as F

from openess_lite import clip
from openess_lite.clip import dense as D
from openess_lite.clip import teacher as CT
from openess_lite.datasets.labels import DSEC11_NAMES, colorize
from openess_lite.datasets.samples import SampleFile
from openess_lite.datasets.synthetic import split_path
from openess_lite.evaluate import segmentation_metrics
from openess_lite.recipes import teacher as TR
from openess_lite.recipes import teacher_data as TD

torch.set_num_threads(1)                 # tiny models: one thread is enough (and the machine is shared)
SMALL = os.environ.get("OPENESS_CI_SMALL") == "1"
START = time.perf_counter()
N = 6 if SMALL else 12                   # test frames used for the numbers below

test = TD.bank_from_sample_file(split_path("test")).subset(slice(0, N))
train_labels = SampleFile(split_path("train")).labels()
images = torch.from_numpy(test.rgb).permute(0, 3, 1, 2).float() / 255   # (N, 3, 112, 160) in [0, 1]
print(f"{N} test frames {tuple(images.shape[-2:])}, {len(train_labels)} training label maps")

# %% [markdown]
# ## 1 · CLIP in one page
#
# CLIP has an image encoder $E_I$ and a text encoder $E_T$ that map into one $D$-dimensional space.
# It was trained on (image, caption) pairs with a contrastive loss: in a batch, the embedding of an
# image must be closer to its own caption than to everyone else's. Afterwards any text is a
# classifier: for an image $x$ and candidate texts $t_1..t_C$,
#
# $$ p(c \mid x) = \mathrm{softmax}_c\big(\tau \cdot \cos(E_I(x), E_T(t_c))\big), \qquad \tau = 100 .$$
#
# `clip.load` returns the model, its image preprocessing and its tokenizer, through open_clip, for a
# real CLIP (`clip.load("ViT-B-16", pretrained="openai")` on a machine that has the weights) or for
# the bundled teachers.

# %%
vit, _, tokenizer = clip.load("openess-synthetic-vit")
dense_tower, _, _ = clip.load("openess-synthetic-dense")
n_params = sum(p.numel() for p in vit.parameters())
print(f"openess-synthetic-vit: {n_params / 1e6:.1f} M parameters, input {vit.visual.image_size}, "
      f"patch {vit.visual.conv1.kernel_size[0]}, pooling '{vit.visual.pool_type}'; "
      f"dense tower pooling '{dense_tower.visual.pool_type}'")

# zero-shot, image level: does a random crop show class c? (ROC AUC of the crop-text cosine)
class_emb = clip.text_embeddings(vit, tokenizer, "dsec11")
auc = TR.image_level_auc(vit, class_emb, test, n=256 if SMALL else 512)
print(f"image-level zero-shot, mean AUC over classes: {auc['mean_auc']:.1f} (chance 50)")
assert auc["mean_auc"] > 70, "the teacher should know which classes a crop shows"

# %% [markdown]
# ## 2 · Prompts: vocabularies × templates
#
# A class name alone is a weak prompt. OpenESS (following MaskCLIP) gives each class a small
# **vocabulary** of names, and writes each name into MaskCLIP's **85 templates** (OpenAI's 80
# ImageNet templates plus 5 "there is a {} in the scene." variants). The class embedding is
#
# $$ t_c = \mathrm{normalize}\Big( \frac{1}{|V_c|\,|S|} \sum_{v \in V_c} \sum_{s \in S}
#       \mathrm{normalize}\big(E_T(s(v))\big) \Big). $$
#
# The DSEC vocabulary below is the one the official code feeds to FC-CLIP: "background" is prompted
# as *sky*, "car" as any of 13 vehicles.

# %%
from openess_lite.clip.prompts import DSEC11_VOCABULARY, MASKCLIP_TEMPLATES, SIMPLE_TEMPLATES

for c, names in DSEC11_VOCABULARY.items():
    print(f"{c:>13}: {', '.join(names)}")
n_sentences = sum(len(v) for v in DSEC11_VOCABULARY.values()) * len(MASKCLIP_TEMPLATES)
print(f"{len(MASKCLIP_TEMPLATES)} templates, e.g. {MASKCLIP_TEMPLATES[1]!r} ... {MASKCLIP_TEMPLATES[-1]!r}: "
      f"{n_sentences} sentences for 11 class embeddings")

one = clip.text_embeddings(vit, tokenizer, {c: v[:1] for c, v in DSEC11_VOCABULARY.items()},
                           templates=SIMPLE_TEMPLATES)
assert class_emb.shape == (11, 128) and torch.allclose(class_emb.norm(dim=1), torch.ones(11), atol=1e-5)
agree = (one * class_emb).sum(1)
print("cosine(one name, one template  vs  full vocabulary x 85 templates):",
      " ".join(f"{a:.2f}" for a in agree))

# any words are a vocabulary: open-world prompts
open_world = clip.text_embeddings(vit, tokenizer, ["red car", "blue car", "stop sign", "hedge"])
print("open-world prompt embeddings:", tuple(open_world.shape))

# %% [markdown]
# ## 3 · Why raw patch tokens fail, and the MaskCLIP trick
#
# A ViT turns the image into patch tokens plus one class token. In a **CLS-pooled** CLIP (OpenAI's),
# only the class token at the output is projected into the joint space and trained against text;
# the output patch tokens are free to carry whatever helps the class token's *attention* in the
# last block. Reading them out ($\mathrm{proj}(\mathrm{ln_{post}}(z_i))$, "tokens" below) gives
# poor dense features.
#
# **MaskCLIP** (Zhou et al., 2022) looks inside that last block. Its attention writes the class
# token as a weighted sum of *value* vectors, $\sum_j a_j\, W_o W_v \mathrm{ln}_1(x_j)$, and the
# output projection then takes it to the joint space. So the value vector of *each* patch, sent
# through the same $W_o$, $\mathrm{ln_{post}}$ and $\mathrm{proj}$, is a per-patch embedding in the
# joint space: skip query-key attention, keep the value path. The official code also keeps the
# residual and the MLP:
#
# $$ v_i = x_i + W_o(W_v\,\mathrm{ln}_1(x_i) + b_v), \qquad v_i \leftarrow v_i + \mathrm{MLP}(\mathrm{ln}_2(v_i)),
#    \qquad f_i = \mathrm{ln_{post}}(v_i)\,\mathrm{proj}. $$
#
# An **average-pooled** tower has no such problem: its image embedding *is* the mean of its
# projected patch tokens, so each token is trained in the joint space and can be read out directly
# (FC-CLIP's convolutional CLIP is dense-friendly for the same reason).

# %%
readouts = ("tokens-whole", "maskclip-whole", "maskclip-value-whole", "tokens-win48", "maskclip-win48")
dense_emb = clip.text_embeddings(dense_tower, tokenizer, "dsec11")
towers = {"CLS-pooled ViT": (vit, class_emb), "avg-pooled ViT": (dense_tower, dense_emb)}
t0 = time.perf_counter()
feats, labs, miou = {}, {}, {}
for tower, (model, emb) in towers.items():
    for r in readouts:
        feats[tower, r] = clip.dense_features(model, images, **CT.READOUTS[r][0])   # (N, D, h, w)
        labs[tower, r] = D.pseudo_labels(D.dense_logits(feats[tower, r], emb), size=(112, 160)).numpy()
        miou[tower, r] = segmentation_metrics(labs[tower, r], test.labels, 11)["miou"]
prior = TD.location_prior(train_labels)
prior_miou = segmentation_metrics(np.broadcast_to(prior, test.labels.shape), test.labels, 11)["miou"]
print(f"mIoU on {N} test frames ({time.perf_counter() - t0:.0f} s); location prior {prior_miou:.1f}")
print(f"{'readout':>16} | {'CLS-pooled ViT':>14} | {'avg-pooled ViT':>14}")
for r in readouts:
    print(f"{r:>16} | {miou['CLS-pooled ViT', r]:14.1f} | {miou['avg-pooled ViT', r]:14.1f}")

cls = {r: miou["CLS-pooled ViT", r] for r in readouts}
assert cls["maskclip-whole"] > 1.2 * cls["tokens-whole"], "MaskCLIP (official form) beats the naive readout"
assert cls["maskclip-value-whole"] > 1.5 * cls["tokens-whole"], "the pure value path, even more so"
assert miou["avg-pooled ViT", "tokens-win48"] > 1.5 * miou["CLS-pooled ViT", "tokens-win48"], "avg-pooled tokens are dense"
assert miou["avg-pooled ViT", "tokens-win48"] > prior_miou


# %% [markdown]
# *whole*: the 112 × 160 frame in one pass (a 14 × 20 patch grid, positional embeddings resized
# bicubically from the 6 × 6 grid the towers were trained on); *win48*: 48-pixel sliding windows every
# 12 pixels, each at the towers' training size, averaged where they overlap.
#
# What the numbers say (the model card has them on all 80 test frames): on the full frame the naive
# readout of the CLS-pooled ViT collapses (4.1% mIoU on the whole test split) and MaskCLIP's value
# path more than doubles it (10.3% official form, 10.5% pure value path), the effect the paper
# relies on; on the few frames here the gap is smaller but the order is the same. This tiny 4-layer tower is
# kinder to the naive readout than a real CLIP when it is read at its own training scale (48-pixel
# windows: about 10% naive against 13% MaskCLIP), and neither beats the location prior. The
# average-pooled tower, read directly, is far better than both (about 31% with 48-pixel windows,
# 34% with 32-pixel windows): this is why OpenESS takes its pseudo-labels from a dense-friendly CLIP
# (FC-CLIP) rather than from MaskCLIP.
#
# ### Exercise: write the MaskCLIP value path
#
# Complete `maskclip_features(visual, x)` for an open_clip `VisionTransformer`. `x` is already
# normalised. Use `D.vit_embed(visual, x)` (patchify + class token + resized positions + `ln_pre`;
# it returns the tokens and the grid `(h, w)`), run every block but the last as usual, then write the
# last block's value path yourself: `blk.ln_1`, the value third of `blk.attn.in_proj_weight` /
# `in_proj_bias`, `blk.attn.out_proj`, the residual and `blk.mlp(blk.ln_2(.))`. Finish with
# `visual.ln_post` and `visual.proj` on the patch tokens, and return `(B, D, h, w)`.

# %%
# EXERCISE: maskclip value path
def maskclip_features(visual, x):
    ### BEGIN SOLUTION
    tokens, (h, w) = D.vit_embed(visual, x)
    blocks = visual.transformer.resblocks
    for blk in blocks[:-1]:
        tokens = blk(tokens)
    blk = blocks[-1]
    width = tokens.shape[-1]
    v = F.linear(blk.ln_1(tokens), blk.attn.in_proj_weight[2 * width:], blk.attn.in_proj_bias[2 * width:])
    v = tokens + blk.attn.out_proj(v)          # query-key attention skipped; residual kept
    v = v + blk.mlp(blk.ln_2(v))               # MLP kept, as in the official code
    f = visual.ln_post(v[:, 1:]) @ visual.proj
    return f.transpose(1, 2).reshape(x.shape[0], -1, h, w)
    ### END SOLUTION


# %%
# TEST: maskclip value path
with torch.no_grad():
    x = D.normalize_images(vit, images[:2])
    mine = maskclip_features(vit.visual, x)
ref = clip.dense_features(vit, images[:2], mode="maskclip")
assert mine.shape == ref.shape == (2, 128, 14, 20), mine.shape
assert torch.allclose(mine, ref, atol=1e-4)
### BEGIN HIDDEN TESTS
with torch.no_grad():
    x2 = D.normalize_images(dense_tower, images[2:3, :, :48, :96])
    assert torch.allclose(maskclip_features(dense_tower.visual, x2),
                          clip.dense_features(dense_tower, images[2:3, :, :48, :96], mode="maskclip"), atol=1e-4)
### END HIDDEN TESTS

# %% [markdown]
# ## 4 · Coarse, fine-grained and adjective prompts
#
# The paper's teaser shows that a text-driven segmenter answers more than its training classes:
# "car" (a coarse class), "van" (a fine-grained sub-type) and "red car" (an attribute). The maps below
# are the cosine between each pixel's feature (the dense tower, 48-pixel windows) and a prompt's
# embedding; the frame is the test frame with the most van pixels. The asserts check, over all
# the test frames here, that "car" scores car pixels above the rest and that "red car" scores red
# vehicles above other vehicles; the "van" margin is printed (it is small for this tiny teacher).

# %%
from openess_lite.synthetic.world import COLOUR_NAMES, SUBTYPE_NAMES
prompts = ["car", "van", "red car"]
pemb = clip.text_embeddings(dense_tower, tokenizer, prompts)
f = F.normalize(feats["avg-pooled ViT", "tokens-win48"], dim=1)  # computed above: (N, D, 112, 160)
sim = torch.einsum("bdhw,cd->bchw", f, pemb).numpy()              # (N, 3, H, W) cosines

car = test.labels == 8
van = car & (test.subtype == SUBTYPE_NAMES.index("van"))
red = car & (test.colour == COLOUR_NAMES.index("red"))
i = int(van.sum((1, 2)).argmax())
fig, ax = plt.subplots(1, 4, figsize=(13, 2.4))
ax[0].imshow(test.rgb[i]); ax[0].set_title("frame")
for k, p in enumerate(prompts):
    ax[k + 1].imshow(sim[i, k], cmap="magma"); ax[k + 1].set_title(f'"{p}"')
for a in ax: a.axis("off")
plt.show()

gap_car = sim[:, 0][car].mean() - sim[:, 0][~car].mean()
gap_van = sim[:, 1][van].mean() - sim[:, 1][car & ~van].mean() if van.any() else float("nan")
gap_red = sim[:, 2][red].mean() - sim[:, 2][car & ~red].mean() if red.any() else float("nan")
print(f'"car": car pixels minus the rest {gap_car:+.3f};  "van": vans minus other vehicles {gap_van:+.3f};  '
      f'"red car": red vehicles minus other vehicles {gap_red:+.3f}')
assert gap_car > 0
assert not red.any() or gap_red > 0

# %% [markdown]
# ## 5 · Pseudo-labels beside the ground truth
#
# The pseudo-label of a pixel is the class whose text embedding is closest to its feature. Their
# quality is what T2E inherits. A fair yardstick is the **location prior**: the most frequent
# training class at each pixel, which knows where road and sky usually are but never looks at the
# image.

# %%
lab_vit, lab_dense = labs["CLS-pooled ViT", "maskclip-win48"], labs["avg-pooled ViT", "tokens-win48"]
show = list(range(min(N, 3)))
fig, ax = plt.subplots(len(show), 5, figsize=(15, 2.1 * len(show)))
for r, i in enumerate(show):
    for c, (img, title) in enumerate([(test.rgb[i], "frame"), (colorize(test.labels[i]), "ground truth"),
                                      (colorize(prior), "location prior"),
                                      (colorize(lab_vit[i]), "CLS ViT + MaskCLIP"),
                                      (colorize(lab_dense[i]), "dense tower")]):
        ax[r, c].imshow(img); ax[r, c].axis("off")
        if r == 0: ax[r, c].set_title(title)
plt.show()
m_dense = segmentation_metrics(lab_dense, test.labels, 11)
print(f"dense tower mIoU {m_dense['miou']:.1f}, CLS ViT + MaskCLIP {miou['CLS-pooled ViT', 'maskclip-win48']:.1f}, "
      f"location prior {prior_miou:.1f}")
print("dense tower per-class IoU:", ", ".join(f"{n} {v:.0f}" for n, v in zip(DSEC11_NAMES, m_dense["iou"])
                                           if v == v))
assert m_dense["miou"] > 1.5 * prior_miou

# %% [markdown]
# ## Appendix · how the bundled teachers were trained
#
# `openess train-teacher --teacher openess-synthetic-dense --minutes 70 --export` renders frames of
# scenes reserved for the teacher (`world.TEACHER_SEEDS`, never the test scenes), cuts square crops
# (half of them centred on a small class: fence, person, pole, wall, sign) and writes each crop a
# caption from what it shows, in the vocabulary's words, sometimes with a colour or a sub-type. The
# label maps are read only to *write* captions; the loss never sees a label map. A caption counts as
# a positive for every crop in the batch it truthfully describes (CLIP's loss with several positives).
# The model card `data/synthetic/TEACHER_CARD.md` lists the configuration, the steps and the metrics.

# %%
from openess_lite.synthetic import world
demo = TD.render_frame_bank(world.TEACHER_SEEDS[:2], [0.3, 0.8], world=world)
writer = TD.CaptionWriter(demo.colour_names, demo.subtype_names)
crops, captions, cap_facts, crop_facts = TD.make_caption_batch(
    np.random.default_rng(0), demo, writer, TD.rare_pixel_index(demo), 6,
    crop_size=CT.crop_size("openess-synthetic-dense"))   # the tower's input size, from its config
fig, ax = plt.subplots(1, 6, figsize=(15, 2.8))
for k in range(6):
    ax[k].imshow(crops[k].permute(1, 2, 0).numpy()); ax[k].axis("off")
    ax[k].set_title(captions[k].replace(" next to", "\nnext to").replace(" and", "\nand"), fontsize=7)
plt.show()
assert not (cap_facts & ~crop_facts).any(), "captions only say what the crop shows"
print(f"notebook ran in {time.perf_counter() - START:.0f} s")

# %% [markdown]
# ## What to try next
#
# * Change the vocabulary: prompt "background" as "sky" and as "background" and compare the IoU.
# * Turn on MaskCLIP+ (`dense_logits(..., prompt_denoise=0.5, keys=..., key_smoothing=1.0)` with
#   `dense_features(..., return_keys=True)`): does it help the CLS-pooled teacher?
# * Load a real CLIP on a machine that has its weights (`clip.load("ViT-B-16", pretrained="openai")`)
#   and run the same cells on the test frames: the code does not change.
# * Notebook 05 turns these pseudo-labels and text embeddings into the T2E loss.
