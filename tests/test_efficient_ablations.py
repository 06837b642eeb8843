"""The annotation-efficient study's ablations: the comparison of a variant study with the bundled
one (hand-worked), and the README's figures for the two bundled ablations, recomputed from the files."""
import pytest

from openess_lite.experiments import report as R


def cells(setting, rows):
    """Fake cells: ``rows`` maps (init, protocol) to per-seed test mIoU, seeds 0, 1, 2."""
    return {"cells": [{"setting": setting, "init": i, "protocol": p, "seed": s, "miou": m}
                      for (i, p), scores in rows.items() for s, m in enumerate(scores)]}


def test_variant_comparison_pairs_the_seeds_of_both_studies():
    """Hand-worked: random Full 30, 31, 32 becomes 33, 35, 34, so the change is 3, 4, 2: mean 3, sd 1,
    half-width t(0.975, 2) / sqrt(3) = 4.303 / 1.732 = 2.484. OpenESS - random is 10 on every seed in
    the base (an interval of width 0) and 8, 8, 11 in the variant (mean 9, sd sqrt(3), half-width 4.303).
    A base cell outside the variant (maskclip) is ignored."""
    base = cells("frame2recon", {("random", "full"): [30, 31, 32], ("openess", "full"): [40, 41, 42],
                                 ("maskclip", "full"): [1, 2, 3]})
    variant = cells("frame2recon", {("random", "full"): [33, 35, 34], ("openess", "full"): [41, 43, 45]})
    cmp = R.variant_comparison(base, variant, "frame2recon")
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
        R.variant_comparison(base, cells("frame2recon", {("random", "full"): [33, 35]}), "frame2recon")
    with pytest.raises(ValueError, match="no frame2voxel cells"):
        R.variant_comparison(base, cells("frame2recon", {("random", "full"): [33, 35, 34]}), "frame2voxel")


def test_plot_variant_draws_both_studies_means_and_the_target():
    """The bars are the two studies' means, in the initialisations' order; the floor is drawn per init."""
    import matplotlib
    matplotlib.use("Agg")
    base = cells("frame2recon", {("random", "full"): [30, 31, 32], ("openess", "full"): [40, 41, 42]})
    variant = cells("frame2recon", {("random", "full"): [33, 35, 34], ("openess", "full"): [41, 43, 45]})
    cmp = R.variant_comparison(base, variant, "frame2recon")
    ax = R.plot_variant(cmp, "full", floor={"random": 36.0})
    heights = [round(bar.get_height(), 6) for bar in ax.patches]
    assert heights == [31, 41, 34, 43]                    # bundled bars first, then the variant's
    assert [t.get_text().split("\n")[0] for t in ax.texts] == ["+3.0", "+2.0"]
    assert len(ax.collections) == 1                       # one floor line, for random only
