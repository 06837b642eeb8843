"""The result blocks of README.md and docs/*.md are what ``docs/build.py`` writes from the bundled files
(as tests/docs/test_notebook_sources.py does for notebooks), and the words ``docs/prose.py`` gives a result
follow its numbers.

After regenerating a result file, run ``python docs/build.py`` and commit the documents it rewrites.
"""
import re

import pytest

from bench_modules import ROOT, load_docs_module
from openess_lite.experiments import annotation_free as AF

pytestmark = pytest.mark.docs   # a committed document against its source: pytest -m "not docs" leaves it out

build = load_docs_module("build")
prose = build.prose


def test_every_committed_block_is_what_the_build_writes():
    stale = build.build(check=True)
    assert not stale, ("result blocks differ from the bundled files (run `python docs/build.py`):\n"
                       + "\n".join(stale))


def test_every_marker_names_a_writer_and_every_writer_is_used():
    used = set()
    for path in build.DOCUMENTS:
        text = path.read_text()
        begins = re.findall(r"<!-- BEGIN GENERATED: ([\w-]+) -->", text)
        ends = re.findall(r"<!-- END GENERATED: ([\w-]+) -->", text)
        assert begins == ends, f"{path.name}: unpaired markers {begins} / {ends}"
        used |= set(begins)
    assert used == set(build.BLOCKS), (set(build.BLOCKS) - used, used - set(build.BLOCKS))


def test_check_mode_reports_a_stale_block_and_leaves_the_file(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("a\n<!-- BEGIN GENERATED: loss_balance -->\nold words\n<!-- END GENERATED: loss_balance -->\nb\n")
    before = page.read_text()
    assert build.build(check=True, documents=[page]) and page.read_text() == before
    build.build(documents=[page])
    assert build.loss_balance() in page.read_text() and page.read_text().startswith("a\n<!-- BEGIN")
    assert build.build(check=True, documents=[page]) == []
    page.write_text("<!-- BEGIN GENERATED: nothing_writes_this -->x<!-- END GENERATED: nothing_writes_this -->")
    with pytest.raises(KeyError, match="nothing_writes_this"):
        build.build(check=True, documents=[page])


def test_readme_fits_one_screen_and_links_every_docs_page():
    readme = (ROOT / "README.md").read_text()
    assert readme.count("\n") <= 200
    for page in sorted((ROOT / "docs").glob("*.md")):
        assert f"docs/{page.name}" in readme, page.name


def test_targets_follow_the_numbers_by_hand():
    """+3.0 over the dense-teacher baseline with its interval above 0 meets the target; the same mean
    with an interval across 0 does not; the own-teacher gap is OpenESS minus that teacher's frame row."""
    def interval(mean, low, high):
        return {"mean": mean, "low": low, "high": high}
    summary = {"openess": {"miou": 30.0}, "paired_differences": {
        "openess-dense_teacher": interval(3.0, 0.5, 5.5), "openess-maskclip": interval(9.0, 8.0, 10.0)}}
    run = {"configs": {"openess": {"pseudo_labels": "dense_teacher"}},
           "teacher_frame_pseudo_labels": {AF.TEACHER_ROWS["dense_teacher"]: {"miou": 24.0},
                                           AF.TEACHER_ROWS["maskclip"]: {"miou": 99.0}}}
    study = {"reference": "ssl", "frame_teachers": {"dense": {"differences": {
        "openess(ssl)-openess(dense)": interval(-0.4, -1.0, 0.2)}}}}
    t = prose.annotation_free_targets(summary, run, study)
    assert t["openess_minus_dense_teacher"]["met"] is True
    assert t["openess_minus_maskclip"]["met"] is False                     # +9 < +10
    assert t["openess_minus_own_teacher_frames"]["value"] == pytest.approx(6.0) and t["openess_minus_own_teacher_frames"]["met"]
    assert t["f2e_ssl_ge_f2e_dense"]["met"] is False
    summary["paired_differences"]["openess-dense_teacher"] = interval(3.0, -0.1, 6.1)
    assert prose.annotation_free_targets(summary, run)["openess_minus_dense_teacher"]["met"] is False
    assert prose.targets_sentence(t).startswith("Targets met: 2 of 4.")
