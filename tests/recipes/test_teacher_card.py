"""The bundled CLIP teachers' card: every figure the card quotes comes from teacher_card.json.

`openess train-teacher --card` measures the teachers and writes `data/synthetic/teacher_card.json`
and `TEACHER_CARD.md` rendered from it (docs/build.py quotes the card's one-sentence summary in
docs/teachers.md). These tests re-render the card from the JSON, so a hand-edited number fails here.
"""
import json
import math
import re

import numpy as np
import pytest

from openess_lite import DATA_DIR, PACKAGE_DIR
from openess_lite import frozen_teachers as FT
from openess_lite.clip.teacher import BUNDLED_TEACHERS
from openess_lite.datasets.labels import DSEC11_NAMES
from openess_lite.recipes import teacher as T

RESULTS = DATA_DIR / T.CARD_RESULTS_FILE


@pytest.fixture(scope="module")
def card():
    assert RESULTS.exists(), f"{RESULTS} is missing: run `openess train-teacher --card`"
    return json.loads(RESULTS.read_text())


def _squash(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def test_card_covers_both_bundled_teachers(card):
    assert set(card) == set(BUNDLED_TEACHERS)
    for name, r in card.items():
        assert set(r["readouts"]) == set(T.CARD_READOUTS[name]) == set(r["heldout_miou"])


def test_chosen_readout_is_the_best_on_held_out_teacher_frames(card):
    """Nothing is chosen on test: the readout is the arg-max of the held-out column."""
    for r in card.values():
        held = r["heldout_miou"]
        assert r["chosen_readout"] == max(held, key=held.get)
        assert r["training"]["heldout_frames"] >= 10


def test_each_miou_is_the_mean_of_its_per_class_iou(card):
    """mIoU = mean over the classes present (None = absent from target and prediction)."""
    for r in card.values():
        for m in [*r["readouts"].values(), r["location_prior"]]:
            present = [v for v in m["iou"] if v is not None and not math.isnan(v)]
            assert m["miou"] == pytest.approx(float(np.mean(present)), abs=1e-6)
            assert all(0 <= v <= 100 for v in present) and 0 <= m["acc"] <= 100


def test_card_markdown_is_rendered_from_the_results(card, tmp_path):
    bundled = (DATA_DIR / T.CARD_FILE).read_text()
    notes = bundled.split("## Notes\n", 1)[1] if "## Notes\n" in bundled else ""
    again = T.write_card(card, tmp_path / T.CARD_FILE, notes=notes).read_text()
    assert again == bundled, "TEACHER_CARD.md differs from what teacher_card.json renders: rerun --card"


def test_target_checks_follow_the_numbers(card):
    """The card's met / NOT met lines are computed, not written: recompute two by hand."""
    dense = card["openess-synthetic-dense"]
    d = dense["readouts"][dense["chosen_readout"]]["miou"]
    checks = {t: ok for t, ok, _ in T.target_checks(card)}
    assert checks["dense teacher >= 45 % mIoU"] == (d >= 45)
    assert checks["dense teacher >= 2.5x the location prior"] == (d >= 2.5 * dense["location_prior"]["miou"])


def _best(c):
    return max(c["heldout_miou"].values())


def test_bundled_teachers_are_the_held_out_best_candidates():
    """Of the recipes tried whose weights exist, the bundled weights have the best held-out mIoU
    (a run whose weights were lost before bundling stays in the file, marked, and cannot be chosen),
    except a pending one: kept beside the bundle, better on held-out frames, waiting for the
    regeneration of everything that depends on the teachers."""
    cands = json.loads(T.CANDIDATES_PATH.read_text())["candidates"]
    assert not any(c["bundled"] and not c.get("weights_kept", True) for c in cands)
    assert not any(c["bundled"] and c.get("pending") for c in cands)
    for name in BUNDLED_TEACHERS:
        mine = [c for c in cands if c["teacher"] == name and c.get("weights_kept", True)]
        settled = [c for c in mine if not c.get("pending")]
        bundled = max(settled, key=_best)
        assert bundled["bundled"] and sum(c["bundled"] for c in mine) == 1
        pending = [c for c in mine if c.get("pending")]
        assert len(pending) <= 1 and all(_best(c) > _best(bundled) for c in pending)


def test_pending_candidates_are_on_disk_with_their_config_and_card():
    """A pending candidate's directory holds its weights (a kit export naming its open_clip config and
    step count), that config as configs/ would hold it, and a card whose held-out column is the
    candidates file's (measured on the same frames, never on test)."""
    cands = json.loads(T.CANDIDATES_PATH.read_text())["candidates"]
    for c in (c for c in cands if c.get("pending")):
        where = PACKAGE_DIR.parent / c["pending"]
        meta = T.teacher_meta(c["teacher"], where / BUNDLED_TEACHERS[c["teacher"]]["file"])
        assert json.loads((where / "configs" / f"{c['teacher']}.json").read_text()) == meta["open_clip_config"]
        assert f"{meta['steps']} steps" in c["training"]
        card = json.loads((where / T.CARD_RESULTS_FILE).read_text())[c["teacher"]]
        assert card["heldout_miou"] == pytest.approx(c["heldout_miou"], abs=0.01)
        assert card["chosen_readout"] == max(card["heldout_miou"], key=card["heldout_miou"].get)
        held = card["heldout_miou"]
        if c["teacher"] == "openess-synthetic-dense":  # its README's readout ablation quotes the two held-out scores
            readme = _squash((where / "README.md").read_text())
            assert f"held-out {held['maskclip-win32']:.1f} against {held['tokens-win32']:.1f}" in readme


def test_bundled_candidate_scores_match_the_card(card):
    """The candidates file and the card measure the bundled weights on the same held-out frames."""
    cands = json.loads(T.CANDIDATES_PATH.read_text())["candidates"]
    for c in cands:
        if c["bundled"]:
            for ro, v in card[c["teacher"]]["heldout_miou"].items():
                assert c["heldout_miou"][ro] == pytest.approx(v, abs=0.01)


def test_pseudo_labels_use_the_chosen_readout(card):
    """The teacher cache (what distillation's pseudo-labels come from) reads the card's choice."""
    for name, r in card.items():
        assert FT.chosen_readout(name) == r["chosen_readout"]


def test_card_notes_quote_the_candidates_file():
    """The hand-written notes compare run 4 with the bundled dense teacher: both figures are the
    candidates file's best held-out readouts."""
    cands = {c["label"]: c for c in json.loads(T.CANDIDATES_PATH.read_text())["candidates"]}
    best = {k: max(cands[k]["heldout_miou"].values()) for k in ("dense64-run4-110min", "dense48-bundled")}
    notes = (DATA_DIR / T.CARD_FILE).read_text().split("## Notes\n", 1)[1]
    assert f"`tokens-win32` {best['dense64-run4-110min']:.1f} against {best['dense48-bundled']:.1f}" in notes
    assert cands["dense64-run4-110min"]["heldout_miou"]["tokens-win32"] == best["dense64-run4-110min"]


def test_card_notes_quote_the_64px_teachers_from_the_files():
    """The notes' paragraph on the bundled 64-px towers: held-out figures from the candidates file, the
    step-count series from its rows, the thin-class IoU and the targets met from the card (test split)."""
    cands = {c["label"]: c for c in json.loads(T.CANDIDATES_PATH.read_text())["candidates"]}
    notes = _squash((DATA_DIR / T.CARD_FILE).read_text().split("## Notes\n", 1)[1])
    for new, old, readout in (("dense64-5500steps", "dense48-bundled", "tokens-win32"),
                              ("vit64-5500steps", "vit48-bundled", "maskclip-win32")):
        assert cands[new]["bundled"] and not cands[old]["bundled"]
        assert max(cands[new]["heldout_miou"], key=cands[new]["heldout_miou"].get) == readout
        assert f"`{readout}` {_best(cands[new]):.1f} against {_best(cands[old]):.1f}" in notes
    series = [(c, int(re.search(r"(\d+) steps", cands[c]["training"]).group(1)))
              for c in ("dense64-run3", "dense64-5500steps", "dense64-run4-110min")]
    quoted = ", ".join(f"{_best(cands[c]):.1f} at {n:,} steps" if i == 0 else f"{_best(cands[c]):.1f} at {n:,}"
                       for i, (c, n) in enumerate(series))
    assert quoted in notes
    card = json.loads(RESULTS.read_text())
    dense = card["openess-synthetic-dense"]
    iou = dense["readouts"][dense["chosen_readout"]]["iou"]
    person, pole = (iou[DSEC11_NAMES.index(k)] for k in ("person", "pole"))
    assert f"person / pole to {person:.1f} / {pole:.1f} % IoU on test, still under 10" in notes
    assert max(person, pole) < 10
    met = [t for t, ok, _ in T.target_checks(card) if ok]
    assert met == ["dense teacher traffic-sign >= 10 % IoU", "MaskCLIP >= 2x the naive patch readout (tokens-whole)"]
    words = {5: "Five", 7: "seven"}
    assert f"{words[len(T.target_checks(card)) - len(met)]} of the {words[len(T.target_checks(card))]} targets are not met" in notes
    vit = card["openess-synthetic-vit"]
    assert vit["location_prior"]["miou"] < vit["readouts"][vit["chosen_readout"]]["miou"] < vit["location_prior"]["miou"] + 5
    cpu = {k: bundled_cpu(k) for k in ("openess-synthetic-dense", "openess-synthetic-vit")}
    lo, hi = sorted(round(v) for v in cpu.values())
    assert f"{lo} to {hi} CPU-min of training loop each" in notes
    per_2h = round(5500 / cpu["openess-synthetic-dense"] * 120, -2)
    assert f"2 CPU-hours buy about {per_2h:,.0f} steps" in notes


def bundled_cpu(name):
    """CPU minutes of a bundled teacher's training loop, from its weights' own record."""
    meta = T.teacher_meta(name, DATA_DIR / BUNDLED_TEACHERS[name]["file"])
    assert meta["steps"] == 5500
    return meta["cpu_minutes"]
