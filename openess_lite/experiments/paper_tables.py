"""The paper's numbers the annotation-efficient study shows beside its own: Tables 2-4 and the
annotation-efficient per-class appendix tables.

The numbers themselves live in one place, :mod:`openess_lite.paper_numbers` (with Table 1, which
:mod:`openess_lite.evaluate` shows); this module names the ones the study and its report read.
"""
from ..paper_numbers import (PAPER_COLUMNS, PAPER_PER_CLASS_EFFICIENT, PAPER_TABLE2, PAPER_TABLE3,
                             PAPER_TABLE3_IMPROVE, PAPER_TABLE4)

__all__ = ["PAPER_TABLE2", "PAPER_TABLE3", "PAPER_TABLE3_IMPROVE", "PAPER_TABLE4", "PAPER_PER_CLASS_EFFICIENT", "PAPER_COLUMNS"]
