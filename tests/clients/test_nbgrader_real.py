"""The assignments of `openess assignments` through real nbgrader: generate, autograde, export.

`openess assignments` writes a solution set with nbgrader cell metadata (and grades without
nbgrader, see tests/test_assignments.py). This test keeps the claim that the solution set is a
valid nbgrader *source* true, with nbgrader itself (the ``[instructor]`` extra), in a temporary
course directory:

1. ``openess assignments --out ... --only 01_event_data`` (the command, in a subprocess);
2. the solution notebook goes to ``source/ps01/``; ``nbgrader generate_assignment ps01`` writes the
   release version, which must have no solution left and match the kit's own student version;
3. two submissions, ``submitted/alice`` (the solution notebook as it is) and ``submitted/bob``
   (the released student version, unanswered); ``nbgrader autograde ps01`` executes and grades both;
4. ``nbgrader export`` writes grades.csv: alice has full marks on the autograded tests, bob zero.
   nbgrader's max_score must agree with the manifest's points (tests plus the written "predict,
   then check" answers, which nbgrader leaves to manual grading, as the manifest says).

Notebook 01 is what the kit's instructors hand out first and runs in seconds; autograde executes
it twice. Skipped only when nbgrader is not installed (``pip install openess-lite[instructor]``).
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import nbformat
import pytest

pytestmark = pytest.mark.clients   # drives a real client: pytest -m "not clients" leaves it out

pytest.importorskip("nbgrader", reason="nbgrader is not installed (pip install openess-lite[instructor])")

REPO = Path(__file__).resolve().parents[2]
NOTEBOOK_STEM = "01_event_data"
ASSIGNMENT = "ps01"
CELL_TIMEOUT_S = 300


def _run(cmd, cwd, timeout=900):
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
               MPLBACKEND="Agg")
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{' '.join(map(str, cmd))} failed ({out.returncode}):\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


def _nbgrader(course: Path, *args, timeout=900):
    return _run([sys.executable, "-m", "nbgrader", *args], course, timeout)


def _code_sources(nb) -> list[str]:
    return [c.source.strip() for c in nb.cells if c.cell_type == "code"]


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    """A course directory after generate_assignment, autograde and export; returns (course, manifest)."""
    tmp = tmp_path_factory.mktemp("nbgrader")
    kit_out = tmp / "assignments"
    _run([sys.executable, "-m", "openess_lite.cli", "assignments", "--out", str(kit_out), "--only", NOTEBOOK_STEM], tmp)
    manifest = json.loads((kit_out / "manifest.json").read_text())
    name = f"{NOTEBOOK_STEM}.ipynb"

    course = tmp / "course"
    (course / "source" / ASSIGNMENT).mkdir(parents=True)
    (course / "nbgrader_config.py").write_text(textwrap.dedent(f"""
        c = get_config()
        c.CourseDirectory.root = {str(course)!r}
        c.CourseDirectory.course_id = "openess-lite"
        c.ExecutePreprocessor.timeout = {CELL_TIMEOUT_S}
        c.Exchange.root = {str(tmp / 'exchange')!r}
    """))
    shutil.copy(kit_out / "solutions" / name, course / "source" / ASSIGNMENT / name)
    _nbgrader(course, "generate_assignment", ASSIGNMENT, "--force")

    released = course / "release" / ASSIGNMENT / name
    for student, notebook in (("alice", kit_out / "solutions" / name), ("bob", released)):
        (course / "submitted" / student / ASSIGNMENT).mkdir(parents=True)
        shutil.copy(notebook, course / "submitted" / student / ASSIGNMENT / name)
    _nbgrader(course, "autograde", ASSIGNMENT, "--create", "--force")
    _nbgrader(course, "export", "--to", str(course / "grades.csv"))
    return course, manifest, kit_out


def test_generate_assignment_strips_the_solutions_like_openess_assignments(course):
    course_dir, manifest, kit_out = course
    name = f"{NOTEBOOK_STEM}.ipynb"
    released = nbformat.read(course_dir / "release" / ASSIGNMENT / name, as_version=4)
    source = nbformat.read(course_dir / "source" / ASSIGNMENT / name, as_version=4)
    text = "\n".join(c.source for c in released.cells)
    assert "### BEGIN SOLUTION" not in text and "### BEGIN HIDDEN TESTS" not in text
    assert "### BEGIN SOLUTION" in "\n".join(c.source for c in source.cells)
    exercises = manifest["notebooks"][0]["exercises"]
    assert text.count("raise NotImplementedError()") >= sum(e.get("kind", "auto") == "auto" for e in exercises)
    assert text.count("YOUR ANSWER HERE") >= sum(e.get("kind") == "manual" for e in exercises)
    # nbgrader's release and the kit's own student version have the same code, cell by cell
    kit_student = nbformat.read(kit_out / "student" / name, as_version=4)
    assert _code_sources(released) == _code_sources(kit_student)


def _grades(course_dir: Path) -> dict[str, dict]:
    with open(course_dir / "grades.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["assignment"] for r in rows} == {ASSIGNMENT}
    return {r["student_id"]: r for r in rows}


def test_autograde_gives_the_solution_full_marks_and_the_blank_version_zero(course):
    course_dir, manifest, _ = course
    entry = manifest["notebooks"][0]
    full, auto = float(entry["points"]), float(entry.get("auto_points", entry["points"]))
    assert auto > 0
    grades = _grades(course_dir)
    assert set(grades) == {"alice", "bob"}
    assert float(grades["alice"]["max_score"]) == pytest.approx(full)     # nbgrader agrees on the total
    # the solution: full marks on every test; written answers wait for a human
    assert float(grades["alice"]["raw_score"]) == pytest.approx(auto)
    assert float(grades["bob"]["raw_score"]) == 0.0                       # unanswered: zero


def test_autograded_notebooks_record_a_score_per_test_cell(course):
    course_dir, manifest, _ = course
    name = f"{NOTEBOOK_STEM}.ipynb"
    exercises = manifest["notebooks"][0]["exercises"]
    expected_points = {f"test_{e['grade_id']}": float(e["points"]) for e in exercises
                       if e.get("kind", "auto") == "auto"}
    manual = {e["grade_id"] for e in exercises if e.get("kind") == "manual"}
    for student, expect_full in (("alice", True), ("bob", False)):
        graded = nbformat.read(course_dir / "autograded" / student / ASSIGNMENT / name, as_version=4)
        graded_cells = {c.metadata["nbgrader"]["grade_id"]: c for c in graded.cells
                        if c.metadata.get("nbgrader", {}).get("grade")}
        assert {g for g, c in graded_cells.items() if c.cell_type == "markdown"} == manual
        test_cells = {g: c for g, c in graded_cells.items() if c.cell_type == "code"}
        assert set(test_cells) == set(expected_points)
        for grade_id, cell in test_cells.items():
            errors = [o for o in cell.outputs if o.output_type == "error"]
            assert bool(errors) != expect_full, f"{student}: {grade_id} outputs {cell.outputs}"
