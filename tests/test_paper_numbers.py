"""The paper's constants against the paper's tables as printed (../shared/PAPER_TABLES.md).

Every number of each table is read from the markdown in reading order and compared with the
constants flattened in the same order, so a dropped, swapped or mistyped value fails.
"""
import re
from pathlib import Path

import pytest

from openess_lite import evaluate as ev
from openess_lite.experiments import paper_tables as pt

TABLES = Path(__file__).resolve().parents[2] / "shared" / "PAPER_TABLES.md"
COLS = ("LP", "1%", "5%", "10%", "20%", "Full")


def _numbers(title: str) -> list:
    """Every number of the table under the heading containing ``title``, in reading order
    ('-' = not reported = None)."""
    if not TABLES.exists():
        pytest.skip(f"{TABLES} not here (the paper's tables ship beside the repository)")
    text = TABLES.read_text()
    start = text.index(title)
    end = text.find("\n### ", start + 1)
    out = []
    for line in text[start: end if end > 0 else None].splitlines():
        if not line.startswith("|") or line.startswith("|---"):
            continue
        for cell in line.strip().strip("|").split("|"):
            cell = cell.strip()
            if re.fullmatch(r"[+-]?\d+\.\d+", cell):
                out.append(float(cell))
            elif cell == "-":
                out.append(None)
    return out


def test_table3_every_number():
    got = []
    for setting in ("frame2voxel", "frame2recon"):
        t = pt.PAPER_TABLE3[setting]
        for init in ("random", "maskclip", "dense_teacher", "openess"):
            got += [t[init][ds][c] for ds in ("DSEC-Semantic", "DDD17-Seg") for c in COLS]
        got += [pt.PAPER_TABLE3_IMPROVE[setting][ds][c] for ds in ("DSEC-Semantic", "DDD17-Seg") for c in COLS]
    assert got == pytest.approx(_numbers("### Table 3"))


def test_table3_improve_row_is_openess_minus_random_but_for_one_misprint():
    wrong = [(s, ds, c) for s, t in pt.PAPER_TABLE3.items() for ds in ("DSEC-Semantic", "DDD17-Seg") for c in COLS
             if abs(t["openess"][ds][c] - t["random"][ds][c] - pt.PAPER_TABLE3_IMPROVE[s][ds][c]) > 0.006]
    assert wrong == [("frame2voxel", "DSEC-Semantic", "LP")]          # printed +33.56, rows give +37.56


def test_table4_every_number():
    got = [v for s in ("frame2voxel", "frame2recon", "frame2spike")
           for row in ("Random init.", "F2E only", "T2E only", "F2E + T2E")
           for v in (pt.PAPER_TABLE4[s][row][c] for c in COLS[:5])]
    assert got == pytest.approx(_numbers("### Table 4"))


@pytest.mark.parametrize("setting", ["frame2voxel", "frame2recon"])
def test_per_class_efficient_every_number(setting):
    got = [v for block in COLS[:5] for init in ("random", "maskclip", "dense_teacher", "openess")
           for r in [pt.PAPER_PER_CLASS_EFFICIENT[setting][block][init]] for v in [r["miou"], *r["iou"], r["acc"]]]
    assert got == pytest.approx(_numbers(f"per_class_dsec11_efficient_{setting}"))


def test_table1_and_annotation_free_per_class_every_number():
    got = []
    for block in (ev.PAPER_TABLE1_ANNOTATION_FREE, ev.PAPER_TABLE1_FULLY_SUPERVISED, ev.PAPER_TABLE1_OPEN_VOCABULARY):
        for r in block.values():
            got += [r["DDD17-Seg"]["acc"], r["DDD17-Seg"]["miou"], r["DSEC-Semantic"]["acc"], r["DSEC-Semantic"]["miou"]]
    assert got == pytest.approx(_numbers("### Table 1"))
    got = [v for r in ev.PAPER_PER_CLASS_DSEC.values() for v in [r["miou"], *r["iou"], r["acc"]]]
    assert got == pytest.approx(_numbers("(tab:per_class_dsec11)"))


def test_table2_every_number():
    printed = [v for v in _numbers("### Table 2") if v is not None]       # '-' only in the venue column
    assert [v for r in pt.PAPER_TABLE2 for v in (r["DDD17"], r["DSEC"])] == pytest.approx(printed)
