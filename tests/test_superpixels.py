"""Superpixels (SLIC, SAM masks), superevents and their statistics."""
import sys

import numpy as np
import pytest
import torch

from openess_lite import events as E
from openess_lite import superpixels as S


def two_tone_image(h=40, w=60, seed=0):
    """Left half dark red, right half light green, with mild noise: one obvious edge."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float64)
    img[:, : w // 2] = (0.6, 0.1, 0.1)
    img[:, w // 2:] = (0.3, 0.9, 0.4)
    return np.clip(img + rng.normal(0, 0.02, img.shape), 0, 1)


def random_events(n, h, w, seed=0):
    rng = np.random.default_rng(seed)
    return E.make_events(rng.integers(0, w, n), rng.integers(0, h, n), np.sort(rng.integers(0, 10_000, n)),
                         rng.choice([-1, 1], n))


# --------------------------------------------------------------------------------------------
# SLIC
# --------------------------------------------------------------------------------------------
def assert_full_contiguous(sp, shape):
    assert sp.shape == shape and sp.dtype == np.int64
    assert np.array_equal(np.unique(sp), np.arange(sp.max() + 1))  # every id 0..M'-1 used


def test_slic_covers_every_pixel_with_contiguous_ids_for_all_input_kinds():
    img = two_tone_image()
    u8 = (img * 255).round().astype(np.uint8)
    as_uint8 = S.slic(u8, 20)
    assert_full_contiguous(as_uint8, (40, 60))
    as_float = S.slic(u8 / 255.0, 20)
    as_torch = S.slic(torch.from_numpy(u8).permute(2, 0, 1).float() / 255.0, 20)
    assert np.array_equal(as_uint8, as_float) and np.array_equal(as_uint8, as_torch)
    gray = S.slic(u8.mean(axis=2).astype(np.uint8), 20)  # DDD17 frames are grayscale
    assert_full_contiguous(gray, (40, 60))


def test_slic_respects_a_strong_edge():
    sp = S.slic(two_tone_image(), 20)
    left = np.zeros((40, 60), bool)
    left[:, :30] = True
    away_from_edge = np.ones((40, 60), bool)
    away_from_edge[:, 29:31] = False   # the sigma=1 pre-blur mixes the two colours right at the edge
    for k in range(sp.max() + 1):
        side = left[(sp == k) & away_from_edge]
        assert side.all() or not side.any(), f"superpixel {k} straddles the colour edge"


def test_slic_count_follows_n_segments_and_presets():
    rng = np.random.default_rng(1)
    img = rng.random((64, 96, 3))
    counts = [S.slic(img, m).max() + 1 for m in (25, 100, 200)]
    assert counts[0] < counts[1] < counts[2]
    assert S.SUPERPIXEL_PRESETS == {"dsec": 100, "ddd17": 25}
    assert np.array_equal(S.slic(img, "ddd17"), S.slic(img, 25))


def test_slic_bad_inputs_raise():
    with pytest.raises(ValueError, match="unknown superpixel preset"):
        S.slic(two_tone_image(), "kitti")
    with pytest.raises(ValueError, match="positive integer"):
        S.slic(two_tone_image(), 0)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        S.slic(np.zeros((2, 8, 8, 3)), 10)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        S.slic(two_tone_image() * 255, 10)
    with pytest.raises(ValueError, match="uint8 or float"):
        S.slic(np.zeros((8, 8, 3), np.int32), 10)
    with pytest.raises(ValueError, match="compactness"):
        S.slic(two_tone_image(), 10, compactness=0)


def test_slic_batch_returns_long_tensor():
    imgs = torch.from_numpy(np.stack([two_tone_image(seed=s) for s in range(2)])).permute(0, 3, 1, 2).float()
    sp = S.slic_batch(imgs, 10)
    assert sp.shape == (2, 40, 60) and sp.dtype == torch.long
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        S.slic_batch(imgs[0], 10)


# --------------------------------------------------------------------------------------------
# SAM masks -> id map
# --------------------------------------------------------------------------------------------
def test_masks_to_ids_hand_made_example():
    big = np.zeros((4, 6), bool)
    big[:, :3] = True                     # 12 px
    small = np.zeros((4, 6), bool)
    small[1:3, 1:3] = True                # 4 px, inside big: painted after it, so it wins
    tiny_right = np.zeros((4, 6), bool)
    tiny_right[0, 5] = True               # 1 px
    # uncovered: columns 3..5 minus (0, 5): one 4-connected blob -> split check below
    ids = S.masks_to_ids([small, tiny_right, big])  # input order must not matter: sorted by area
    expected = np.array([[0, 0, 0, 3, 3, 2],
                         [0, 1, 1, 3, 3, 3],
                         [0, 1, 1, 3, 3, 3],
                         [0, 0, 0, 3, 3, 3]])
    assert np.array_equal(ids, expected)


def test_masks_to_ids_keeps_separate_uncovered_areas_apart_and_accepts_sam_records():
    m = np.zeros((3, 7), bool)
    m[:, 2:5] = True                      # a vertical band splits the uncovered area in two
    ids = S.masks_to_ids([{"segmentation": m, "area": int(m.sum())}])
    assert np.array_equal(ids, np.array([[1, 1, 0, 0, 0, 2, 2]] * 3))
    assert not np.any(ids[:, [0, 1, 5, 6]] == 0)  # uncovered pixels are not merged into id 0


def test_masks_to_ids_drops_hidden_masks_and_handles_empty():
    a = np.ones((2, 2), bool)
    b = np.ones((2, 2), bool)             # same area as a, painted after it: a vanishes
    ids = S.masks_to_ids([a, b])
    assert np.array_equal(ids, np.zeros((2, 2), np.int64))
    assert np.array_equal(S.masks_to_ids([], shape=(2, 3)), np.zeros((2, 3), np.int64))
    with pytest.raises(ValueError, match="pass shape"):
        S.masks_to_ids([])
    with pytest.raises(ValueError, match="mask 1 has shape"):
        S.masks_to_ids([a, np.ones((3, 3), bool)])
    with pytest.raises(ValueError, match="segmentation"):
        S.masks_to_ids([{"area": 4}])


def test_sam_missing_checkpoint_raises(tmp_path):
    with pytest.raises(FileNotFoundError, match="SAM checkpoint .* not found"):
        S.sam_superpixels(two_tone_image(), tmp_path / "sam_vit_h.pth")


def test_sam_missing_package_raises(tmp_path, monkeypatch):
    ckpt = tmp_path / "sam_vit_b.pth"
    ckpt.write_bytes(b"not really weights")
    monkeypatch.setitem(sys.modules, "segment_anything", None)  # makes `import segment_anything` fail
    with pytest.raises(ImportError, match="pip install segment_anything"):
        S.sam_superpixels(two_tone_image(), ckpt, model_type="vit_b")


# --------------------------------------------------------------------------------------------
# superevents
# --------------------------------------------------------------------------------------------
def test_superevents_group_every_event_by_its_pixel():
    sp = S.slic(two_tone_image(), 12)
    ev = random_events(2000, 40, 60)
    ids = S.event_superpixel_ids(ev, sp)
    slow = np.array([sp[e["y"], e["x"]] for e in ev])
    assert np.array_equal(ids, slow)
    counts = S.superevent_counts(ev, sp)
    groups = S.superevents(ev, sp)
    assert len(groups) == len(counts) == sp.max() + 1
    assert [len(g) for g in groups] == counts.tolist()
    assert counts.sum() == len(ev)                           # conservation
    for k, g in enumerate(groups):
        assert np.all(sp[g["y"], g["x"]] == k)
        assert np.all(np.diff(g["t"]) >= 0)                  # each superevent still time-sorted


def test_superevents_need_aligned_grids():
    sp = np.zeros((10, 10), np.int64)
    ev = E.make_events([12], [1], [0], [1])
    with pytest.raises(ValueError, match="outside a sensor of width 10"):
        S.superevent_counts(ev, sp)
    with pytest.raises(ValueError, match=r"\(H, W\) id map"):
        S.superevent_counts(ev, np.zeros((2, 10, 10), np.int64))


def test_pixel_superevents_count_nonzero_encoded_pixels():
    sp = np.array([[0, 0, 1], [2, 2, 1]])
    vox = np.zeros((3, 2, 3), np.float32)
    vox[0, 0, 0] = 1.0
    vox[2, 0, 1] = -0.5
    vox[1, 1, 2] = 2.0
    assert S.pixel_superevents(vox, sp).tolist() == [2, 1, 0]
    assert S.pixel_superevents(torch.from_numpy(vox), sp).tolist() == [2, 1, 0]
    with pytest.raises(ValueError, match="aligned"):
        S.pixel_superevents(vox[:, :1], sp)


# --------------------------------------------------------------------------------------------
# statistics and self-conflict
# --------------------------------------------------------------------------------------------
def test_sizes_and_histogram_are_consistent():
    maps = [S.slic(two_tone_image(seed=s), 15) for s in range(3)]
    sizes = S.superpixel_sizes(maps[0])
    assert sizes.sum() == 40 * 60
    stats = S.size_statistics(maps)
    assert stats["count"] == sum(m.max() + 1 for m in maps) and stats["empty"] == 0
    hist, edges = S.size_histogram(maps, bins=5)
    assert hist.sum() == stats["count"] and len(edges) == 6
    evs = [random_events(500, 40, 60, seed=s) for s in range(3)]
    ev_stats = S.size_statistics(maps, events=evs)
    assert ev_stats["count"] == stats["count"] and ev_stats["mean"] * ev_stats["count"] == pytest.approx(1500)
    with pytest.raises(ValueError, match="event windows"):
        S.size_statistics(maps, events=evs[:2])


def test_majority_labels_and_self_conflict_hand_example():
    sp = np.array([[0, 0, 1, 1], [2, 2, 3, 3]])
    lab = np.array([[5, 5, 5, 1], [1, 255, 255, 255]])
    assert S.majority_labels(sp, lab).tolist() == [5, 1, 1, -1]  # ties go to the smaller id
    # superpixels with a class: 5, 1, 1 -> 6 ordered negative pairs, 2 of them same-class
    stats = S.self_conflict(sp, lab)
    assert stats["negative_pairs"] == 6 and stats["same_class_pairs"] == 2
    assert stats["conflict_rate"] == pytest.approx(1 / 3)
    assert stats["anchors_with_conflict"] == pytest.approx(2 / 3)
    assert stats["conflicts_per_anchor"] == pytest.approx(2 / 3)
    # a batch of two copies: each class-5 superpixel now has a same-class negative too
    batch = S.self_conflict([sp, sp], [lab, lab])
    assert batch["negative_pairs"] == 30 and batch["same_class_pairs"] == 2 * 1 + 4 * 3
    with pytest.raises(ValueError, match="same shape"):
        S.majority_labels(sp, lab[:, :2])


def test_relabel_contiguous_keeps_order():
    assert S.relabel_contiguous(np.array([[7, 3], [3, 10]])).tolist() == [[1, 0], [0, 2]]
