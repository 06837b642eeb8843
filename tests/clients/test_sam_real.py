"""SAM superpixels through the real ``segment_anything`` package, then the F2E loss on them.

No SAM weights can be downloaded in CI, so the test builds a *randomly initialised* ``vit_b`` with
segment_anything's own model registry, saves its state dict as a checkpoint file and hands that
path to :func:`openess_lite.superpixels.sam_superpixels`, exactly as a user hands it
``sam_vit_b_01ec64.pth``. Random weights give noise masks, so the test checks the *contract*, not
the quality:

* the id map has the image's shape and covers every pixel with ids exactly ``0 .. M-1``;
* it is the partition the painting rule of :func:`masks_to_ids` gives for the masks SAM really
  returned (captured from ``SamAutomaticMaskGenerator.generate``), checked pixel by pixel with a
  slow loop: each pixel belongs to the smallest mask covering it (the later one on ties), and
  uncovered pixels to their 4-connected uncovered component;
* :func:`openess_lite.losses.f2e_loss` accepts the ids and equals InfoNCE written out with loops.

vit_b always encodes a 1024 x 1024 input (SAM resizes and pads any image to it), so one call takes
about a minute on one CPU thread, whatever the image size; the image is kept small so the mask
post-processing and the slow loops are cheap.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from openess_lite.losses import f2e_loss
from openess_lite.superpixels import sam_superpixels

pytestmark = pytest.mark.clients   # drives a real client: pytest -m "not clients" leaves it out

segment_anything = pytest.importorskip(
    "segment_anything", reason="segment_anything is not installed (pip install openess-lite[sam])")

IMAGE_H, IMAGE_W = 24, 32
# Random weights predict low IoUs and unstable masks; with SAM's default thresholds (0.88, 0.95)
# every mask is filtered out and the map is one uncovered region. Let every mask through instead.
RELAXED = dict(points_per_side=2, pred_iou_thresh=-1e9, stability_score_thresh=0.0)


def _test_image() -> np.ndarray:
    """Two flat halves plus noise: uint8 (H, W, 3)."""
    rng = np.random.default_rng(0)
    img = np.zeros((IMAGE_H, IMAGE_W, 3), np.uint8)
    img[:, IMAGE_W // 2:] = (200, 60, 40)
    return np.clip(img + rng.integers(0, 40, img.shape), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def sam_run(tmp_path_factory):
    """Run the adapter once on a random vit_b checkpoint; return (image, ids, SAM's mask records)."""
    torch.manual_seed(0)
    model = segment_anything.sam_model_registry["vit_b"](checkpoint=None)   # random initialisation
    checkpoint = tmp_path_factory.mktemp("sam") / "sam_vit_b_random.pth"
    torch.save(model.state_dict(), checkpoint)
    del model

    generator = segment_anything.SamAutomaticMaskGenerator
    original = generator.generate
    captured = []

    def spy(self, image):
        records = original(self, image)
        captured.append((image.copy(), records))
        return records

    generator.generate = spy
    try:
        image = _test_image()
        ids = sam_superpixels(image, checkpoint, model_type="vit_b", **RELAXED)
    finally:
        generator.generate = original
    assert len(captured) == 1, "sam_superpixels should call SamAutomaticMaskGenerator.generate once"
    seen_by_sam, records = captured[0]
    np.testing.assert_array_equal(seen_by_sam, image)   # uint8 RGB goes to SAM unchanged
    return image, ids, records


def test_sam_ids_cover_every_pixel_with_contiguous_ids(sam_run):
    image, ids, records = sam_run
    assert ids.shape == image.shape[:2]
    assert np.issubdtype(ids.dtype, np.integer)
    assert ids.min() == 0
    np.testing.assert_array_equal(np.unique(ids), np.arange(ids.max() + 1))   # 0 .. M-1, none missing
    assert len(records) >= 1, "with the relaxed thresholds SAM should return at least one mask"
    for r in records:
        assert r["segmentation"].shape == image.shape[:2]


def _components_slow(mask: np.ndarray) -> np.ndarray:
    """4-connected components of a boolean mask by flood fill: int (H, W), -1 outside, 0.. inside."""
    comp = np.full(mask.shape, -1, np.int64)
    n = 0
    for y0, x0 in zip(*np.nonzero(mask)):
        if comp[y0, x0] >= 0:
            continue
        stack = [(y0, x0)]
        comp[y0, x0] = n
        while stack:
            y, x = stack.pop()
            for yy, xx in ((y - 1, x), (y + 1, x), (y, x - 1), (y, x + 1)):
                if 0 <= yy < mask.shape[0] and 0 <= xx < mask.shape[1] and mask[yy, xx] and comp[yy, xx] < 0:
                    comp[yy, xx] = n
                    stack.append((yy, xx))
        n += 1
    return comp


def test_sam_ids_follow_the_painting_rule_on_the_real_masks(sam_run):
    image, ids, records = sam_run
    masks = [np.asarray(r["segmentation"], bool) for r in records]
    areas = [int(m.sum()) for m in masks]
    H, W = ids.shape
    owner = {}   # pixel -> a label naming the region it must be in
    uncovered = np.ones((H, W), bool)
    for y in range(H):
        for x in range(W):
            covering = [k for k, m in enumerate(masks) if m[y, x] and areas[k] > 0]
            if covering:
                # painted largest first, so the smallest covering mask wins; on equal areas the
                # one later in SAM's list is painted later and wins
                smallest = min(areas[k] for k in covering)
                owner[y, x] = ("mask", max(k for k in covering if areas[k] == smallest))
                uncovered[y, x] = False
    comp = _components_slow(uncovered)
    for y, x in zip(*np.nonzero(uncovered)):
        owner[y, x] = ("uncovered", int(comp[y, x]))
    # the same partition: pixels share an id exactly when they share an owner
    pairs = {(owner[y, x], int(ids[y, x])) for y in range(H) for x in range(W)}
    owners_of_id, ids_of_owner = {}, {}
    for o, i in pairs:
        owners_of_id.setdefault(i, set()).add(o)
        ids_of_owner.setdefault(o, set()).add(i)
    assert all(len(v) == 1 for v in owners_of_id.values()), "one id holds pixels of two regions"
    assert all(len(v) == 1 for v in ids_of_owner.values()), "one region is split over two ids"


def _info_nce_slow(ev: torch.Tensor, fr: torch.Tensor, ids: np.ndarray, tau: float) -> float:
    """InfoNCE over superpixel means with plain loops: ev, fr (D, H, W) float64, ids (H, W)."""
    regions = sorted(set(ids.ravel().tolist()))
    def mean_unit(feats, k):
        ys, xs = np.nonzero(ids == k)
        v = sum(feats[:, y, x] for y, x in zip(ys, xs)) / len(ys)
        return v / v.norm()
    e = [mean_unit(ev, k) for k in regions]
    f = [mean_unit(fr, k) for k in regions]
    total = 0.0
    for a in range(len(regions)):
        scores = [float(e[a] @ f[b]) / tau for b in range(len(regions))]
        total += -(scores[a] - math.log(sum(math.exp(s) for s in scores)))
    return total / len(regions)


def test_f2e_loss_runs_on_sam_regions(sam_run):
    _, ids, _ = sam_run
    torch.manual_seed(1)
    D, (H, W) = 8, ids.shape
    ev = torch.randn(1, D, H, W, dtype=torch.float64, requires_grad=True)
    fr = torch.randn(1, D, H, W, dtype=torch.float64)
    sp = torch.from_numpy(ids)[None].long()
    loss, details = f2e_loss(ev, fr, sp, tau=0.07, return_details=True)
    M = int(ids.max()) + 1
    assert details["logits"].shape == (M, M)                      # every SAM region takes part
    value = float(loss.detach())
    assert math.isfinite(value) and value > 0
    assert value == pytest.approx(_info_nce_slow(ev[0].detach(), fr[0], ids, 0.07), rel=1e-9)
    loss.backward()
    assert torch.isfinite(ev.grad).all() and float(ev.grad.abs().sum()) > 0
