"""Tests of the assignment generator (`openess assignments`) and the autograder (`openess grade`).

Most tests use tests/fixtures/tiny_assignment.ipynb (three numpy exercises, about a second to
run); the kit's own notebooks are checked statically (student versions are valid Python with
the solutions replaced exactly where the exercises are), without executing them.
"""
from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
import re
from pathlib import Path

import nbformat
import pytest

from openess_lite import assignments as A
from openess_lite import cli
from openess_lite import grade as G

FIXTURES = Path(__file__).parent / "fixtures"
TINY = FIXTURES / "tiny_assignment.ipynb"
NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
STUB = "raise NotImplementedError()"


# --------------------------------------------------------------------------- helpers
def _tiny():
    return nbformat.read(TINY, as_version=4)


def _cell_index(nb, marker: str) -> int:
    return next(i for i, c in enumerate(nb.cells) if c.source.startswith(marker))


def _write(nb, path: Path) -> Path:
    nbformat.write(nb, path)
    return path


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _grade_against(path: Path, solution: Path, **kwargs) -> G.GradeReport:
    """Grade ``path`` against ``solution`` and check that the submission's bytes did not change."""
    before = _digest(path)
    report = G.grade_notebook(path, solution, **kwargs)
    assert _digest(path) == before, "grading modified the submission file"
    return report


def _grade(path: Path, **kwargs) -> G.GradeReport:
    return _grade_against(path, TINY, **kwargs)


def _scores(report: G.GradeReport) -> dict[str, float]:
    return {r.name: r.score for r in report.results}


def _reasons(report: G.GradeReport) -> dict[str, str]:
    return {r.name: r.reason for r in report.results}


def _python_source(cell_source: str) -> str:
    """The cell without IPython magics / shell lines, so that ``ast`` can parse it."""
    return "\n".join("" if line.lstrip().startswith(("%", "!")) else line
                     for line in cell_source.splitlines())


@pytest.fixture(scope="module")
def student_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("assignments")
    A.write_assignments(out, FIXTURES)
    return out / "student" / TINY.name


def _student():
    return A.student_version(_tiny(), TINY.name)


# --------------------------------------------------------------------------- finding exercises
def test_fixture_matches_its_generator():
    spec = importlib.util.spec_from_file_location("make_tiny", FIXTURES / "make_tiny_assignment.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert [c.source for c in module.build().cells] == [c.source for c in _tiny().cells]


def test_find_exercises_reads_names_points_and_cells():
    found = A.find_exercises(_tiny())
    assert [(e.name, e.points, e.exercise_cell, e.test_cell, e.hidden_tests) for e in found] == [
        ("clip to unit range", 1.0, 2, 3, True),
        ("mean of squares", 2.0, 5, 6, True),
        ("count positives", 1.0, 7, 8, True),
    ]
    assert found[0].grade_id == "clip_to_unit_range"


def test_markers_tolerate_nbval_lines_and_blank_lines():
    cell = nbformat.v4.new_code_cell("\n# NBVAL_IGNORE_OUTPUT\n# TEST: a b\nassert True")
    assert A.test_name(cell) == "a b"
    assert A.exercise_name(cell) is None
    # a marker that is not the first line does not count
    assert A.test_name(nbformat.v4.new_code_cell("x = 1\n# TEST: late")) is None


def test_replace_regions_keeps_the_indentation_of_the_begin_line():
    source = ("def f(rows):\n"
              "    for r in rows:\n"
              "        ### BEGIN SOLUTION\n"
              "        x = 1\n"
              "        y = 2\n"
              "        ### END SOLUTION\n"
              "    return 0")
    new, count = A.replace_regions(source, A.BEGIN_SOLUTION, A.END_SOLUTION, A.CODE_STUB)
    assert count == 1
    assert new == ("def f(rows):\n"
                   "    for r in rows:\n"
                   "        # YOUR CODE HERE\n"
                   "        raise NotImplementedError()\n"
                   "    return 0")
    removed, count = A.replace_regions("a\n### BEGIN HIDDEN TESTS\nb\n### END HIDDEN TESTS\nc",
                                       A.BEGIN_HIDDEN, A.END_HIDDEN, ())
    assert (removed, count) == ("a\nc", 1)


@pytest.mark.parametrize("cells, match", [
    (["# EXERCISE: a\n### BEGIN SOLUTION\nx = 1"], "never closed"),
    (["# EXERCISE: a\nx = 1\n### END SOLUTION"], "without a"),
    (["# TEST: a\n### BEGIN HIDDEN TESTS\n### BEGIN HIDDEN TESTS\n### END HIDDEN TESTS"], "inside another"),
    (["# EXERCISE: a\nx = 1"], "no '# TEST: <same name>' cell"),
    (["# TEST: a\nassert x", "# EXERCISE: a\nx = 1"], "comes after its test cell"),
    (["# TEST: a\nassert True", "# TEST: a\nassert True"], "appears twice"),
    (["# EXERCISE: a\nx=1", "# EXERCISE: a\nx=1", "# TEST: a\nassert x"], "appears twice"),
    (["# TEST: a b\nassert True", "# TEST: A, b!\nassert True"], "differ only in punctuation"),
])
def test_malformed_exercises_are_refused_with_a_clear_error(cells, match):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(s) for s in cells])
    with pytest.raises(ValueError, match=match):
        A.find_exercises(nb, "bad.ipynb")


# --------------------------------------------------------------------------- student versions
def _check_student_version(original, student):
    """The checks every student version must pass (fixture and real notebooks alike)."""
    exercises = A.find_exercises(original)
    exercise_cells = {e.exercise_cell for e in exercises}
    test_cells = {e.test_cell for e in exercises}
    assert len(student.cells) == len(original.cells)
    for index, (old, new) in enumerate(zip(original.cells, student.cells)):
        regions = len(re.findall(rf"^\s*{A.BEGIN_SOLUTION}\s*$", old.source, re.MULTILINE))
        assert A.BEGIN_SOLUTION not in new.source and A.BEGIN_HIDDEN not in new.source
        if new.cell_type == "code":
            assert new.outputs == [] and new.execution_count is None
            ast.parse(_python_source(new.source))  # still valid Python after the surgery
        if index in exercise_cells:
            assert regions >= 1, f"exercise cell {index} has no solution region"
            stub = STUB if new.cell_type == "code" else A.MARKDOWN_STUB
            assert new.source.count(stub) == old.source.count(stub) + regions
        elif index in test_cells:
            kept = A.replace_regions(old.source, A.BEGIN_HIDDEN, A.END_HIDDEN, ())[0]
            assert new.source == kept
            assert new.metadata["deletable"] is False and new.metadata["editable"] is False
        elif regions == 0:
            assert new.source == old.source, f"cell {index} is no exercise but was changed"


def test_student_version_replaces_solutions_exactly_in_exercise_cells():
    original = _tiny()
    student = _student()
    _check_student_version(original, student)
    # the original is left as it was
    assert [c.source for c in original.cells] == [c.source for c in _tiny().cells]
    stubbed = [i for i, c in enumerate(student.cells) if STUB in c.source]
    assert stubbed == [2, 5, 7]


def test_student_version_raises_not_implemented_only_from_exercise_cells():
    student = _student()
    runner = G._Runner(student, FIXTURES, timeout_s=30)
    runner.start()
    try:
        runs = {i: runner.run(i) for i, c in enumerate(student.cells) if c.cell_type == "code"}
    finally:
        runner.stop()
    not_implemented = {i for i, r in runs.items() if r.ename == "NotImplementedError"}
    # top-level exercise: raises in its own cell; function exercises: raise when their test calls them
    assert not_implemented == {5, 3, 8}
    for i in not_implemented:
        traceback = "\n".join(student.cells[i].outputs[-1]["traceback"])
        assert STUB in re.sub(r"\x1b\[[0-9;]*m", "", traceback)
    # everything else ran, except the test of the top-level exercise (its variable is missing)
    assert {i for i, r in runs.items() if r.status != "ok"} == {3, 5, 6, 8}
    assert runs[6].ename == "NameError"


def test_generator_writes_student_solutions_and_manifest(tmp_path, capsys):
    assert cli.main(["assignments", "--out", str(tmp_path), "--notebooks", str(FIXTURES)]) == 0
    assert "3 exercise(s), 4 point(s)" in capsys.readouterr().out
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["format"] == A.MANIFEST_FORMAT and manifest["total_points"] == 4
    assert [e["name"] for e in manifest["notebooks"][0]["exercises"]] == [
        "clip to unit range", "mean of squares", "count positives"]
    solution = nbformat.read(tmp_path / "solutions" / TINY.name, as_version=4)
    assert [c.source for c in solution.cells] == [c.source for c in _tiny().cells]
    assert solution.cells[2].metadata["nbgrader"]["solution"] is True
    assert solution.cells[6].metadata["nbgrader"] == {
        "grade": True, "grade_id": "test_mean_of_squares", "locked": True, "points": 2.0,
        "schema_version": 3, "solution": False, "task": False}
    student = nbformat.read(tmp_path / "student" / TINY.name, as_version=4)
    _check_student_version(_tiny(), student)
    assert student.metadata["openess_assignment"]["source"] == TINY.name
    assert ("| tiny_assignment.ipynb | clip to unit range (1); mean of squares (2); count positives (1) | 4 |"
            in (tmp_path / "README.md").read_text())


def test_generator_refuses_missing_folders_and_unknown_names(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        A.write_assignments(tmp_path / "out", tmp_path / "nowhere")
    with pytest.raises(ValueError, match="no notebook in"):
        A.write_assignments(tmp_path / "out", tmp_path)  # a folder without notebooks
    with pytest.raises(ValueError, match="no notebook with exercises named"):
        A.write_assignments(tmp_path / "out", FIXTURES, only=["99_missing"])
    with pytest.raises(ValueError, match="inside the source notebooks"):
        A.write_assignments(FIXTURES / "course", FIXTURES)
    assert not (FIXTURES / "course").exists()


# --------------------------------------------------------------------------- the grader
def test_solutions_get_full_marks():
    report = _grade(TINY)
    assert report.score == report.total == 4
    assert set(_reasons(report).values()) == {"passed"}
    assert "total" in report.table() and "passed" in report.table()


def test_untouched_student_version_gets_zero(student_path):
    report = _grade(student_path)
    assert report.score == 0 and report.total == 4
    reasons = _reasons(report)
    assert all("NotImplementedError" in r for r in reasons.values()), reasons
    assert reasons["mean of squares"].startswith("exercise cell")


def test_one_exercise_solved_gets_partial_marks(tmp_path):
    nb = _student()
    i = _cell_index(nb, "# EXERCISE: mean of squares")
    nb.cells[i].source = "# EXERCISE: mean of squares\nvalues = np.arange(5.0)\nmean_sq = float(np.mean(values * values))"
    report = _grade(_write(nb, tmp_path / "partial.ipynb"))
    assert _scores(report) == {"clip to unit range": 0, "mean of squares": 2, "count positives": 0}


def test_hidden_tests_are_restored_and_edited_tests_do_not_count(tmp_path):
    nb = _student()
    # passes the visible assert only: returns int, the hidden test wants a float
    i = _cell_index(nb, "# EXERCISE: mean of squares")
    nb.cells[i].source = "# EXERCISE: mean of squares\nmean_sq = 6"
    # a student who rewrites a test cell to pass gains nothing
    j = _cell_index(nb, "# TEST: clip to unit range")
    nb.cells[j].source = "# TEST: clip to unit range\npass"
    report = _grade(_write(nb, tmp_path / "cheat.ipynb"))
    assert report.score == 0
    assert _reasons(report)["mean of squares"].startswith("test failed: AssertionError")


def test_a_broken_plain_cell_is_named_as_the_likely_cause(tmp_path):
    nb = nbformat.read(TINY, as_version=4)
    nb.cells[1].source = "raise RuntimeError('broken setup')\nimport numpy as np"
    report = _grade(_write(nb, tmp_path / "broken.ipynb"))
    reason = _reasons(report)["clip to unit range"]
    assert reason.startswith("test cell:") and "first cell 1: RuntimeError: broken setup" in reason
    assert _scores(report)["count positives"] == 1  # pure Python, needs no numpy


def test_deleted_test_cell_scores_zero_and_the_rest_is_still_graded(tmp_path):
    nb = nbformat.read(TINY, as_version=4)
    del nb.cells[_cell_index(nb, "# TEST: count positives")]
    report = _grade(_write(nb, tmp_path / "deleted.ipynb"))
    assert _scores(report) == {"clip to unit range": 1, "mean of squares": 2, "count positives": 0}
    assert "test cell deleted" in _reasons(report)["count positives"]


@pytest.mark.clients   # starts a real outside program (see docs/testing.md)
def test_hanging_cell_is_stopped_and_later_exercises_still_count(tmp_path):
    nb = nbformat.read(TINY, as_version=4)
    i = _cell_index(nb, "# EXERCISE: mean of squares")
    nb.cells[i].source = "# EXERCISE: mean of squares\nwhile True:\n    pass"
    report = _grade(_write(nb, tmp_path / "hang.ipynb"), timeout_s=2)
    assert _scores(report) == {"clip to unit range": 1, "mean of squares": 0, "count positives": 1}
    assert "time limit exceeded" in _reasons(report)["mean of squares"]
    assert report.notes == []  # the interrupt was enough, no restart needed


@pytest.mark.clients   # starts a real outside program (see docs/testing.md)
def test_kernel_that_ignores_the_interrupt_is_restarted(tmp_path, monkeypatch):
    monkeypatch.setattr(G, "PROBE_TIMEOUT_S", 1)
    nb = nbformat.read(TINY, as_version=4)
    i = _cell_index(nb, "# EXERCISE: mean of squares")
    nb.cells[i].source = ("# EXERCISE: mean of squares\nimport signal\n"
                          "signal.signal(signal.SIGINT, signal.SIG_IGN)\nwhile True:\n    pass")
    report = _grade(_write(nb, tmp_path / "stubborn.ipynb"), timeout_s=2)
    # the fresh kernel has lost the state before the hang, but the last exercise needs none of it
    assert _scores(report) == {"clip to unit range": 1, "mean of squares": 0, "count positives": 1}
    assert "time limit exceeded" in _reasons(report)["mean of squares"]
    assert "restarted" in report.notes[0]


def test_grade_command_prints_a_table_and_writes_json(tmp_path, student_path, capsys):
    out = tmp_path / "grades.json"
    assert cli.main(["grade", str(student_path), "--solution", str(TINY), "--json", str(out),
                     "--executed", str(tmp_path / "graded")]) == 0
    printed = capsys.readouterr().out
    assert re.search(r"^total\s+4\s+0$", printed, re.MULTILINE), printed
    assert json.loads(out.read_text())[0]["score"] == 0
    assert (tmp_path / "graded" / "tiny_assignment.graded.ipynb").is_file()


def test_grade_command_goes_on_after_a_submission_it_cannot_read(tmp_path, capsys):
    junk = tmp_path / "junk.ipynb"
    junk.write_text("{not a notebook")
    out = tmp_path / "grades.json"
    assert cli.main(["grade", str(junk), str(TINY), "--solution", str(TINY), "--json", str(out)]) == 1
    captured = capsys.readouterr()
    assert "cannot grade" in captured.err and "not a readable Jupyter notebook" in captured.err
    assert re.search(r"^total\s+4\s+4$", captured.out, re.MULTILINE), captured.out
    graded = json.loads(out.read_text())
    assert "error" in graded[0] and graded[1]["score"] == 4


def test_solution_is_found_by_metadata_name_or_test_names(tmp_path, student_path):
    renamed = tmp_path / "alice_tiny.ipynb"
    renamed.write_bytes(student_path.read_bytes())
    sub = nbformat.read(renamed, as_version=4)
    assert G.find_solution(sub, renamed, FIXTURES) == TINY  # via the metadata stamp
    sub.metadata["openess_assignment"]["source"] = "../fixtures/" + TINY.name
    other = tmp_path / "solutions"
    other.mkdir()
    _write(_tiny(), other / TINY.name)
    # a path in the metadata is cut to its file name: the solution stays inside the folder given
    assert G.find_solution(sub, renamed, other) == other / TINY.name
    sub.metadata.pop("openess_assignment")
    assert G.find_solution(sub, renamed, FIXTURES) == TINY  # via the shared test names
    with pytest.raises(ValueError, match="cannot tell which notebook"):
        G.find_solution(nbformat.v4.new_notebook(), renamed, FIXTURES)


def test_grader_refuses_bad_input_with_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        G.grade_notebook(tmp_path / "missing.ipynb", TINY)
    junk = tmp_path / "junk.ipynb"
    junk.write_text("this is not json")
    with pytest.raises(ValueError, match="not a readable Jupyter notebook"):
        G.grade_notebook(junk, TINY)
    with pytest.raises(ValueError, match="positive number of seconds"):
        G.grade_notebook(TINY, TINY, timeout_s=0)
    with pytest.raises(ValueError, match="must not be the submission"):
        copy = _write(_tiny(), tmp_path / "copy.ipynb")
        G.grade_notebook(copy, TINY, executed_out=copy)


# --------------------------------------------------------------------------- the kit's notebooks
KIT_NOTEBOOKS = sorted(NOTEBOOKS.glob("[0-9][0-9]*.ipynb"))  # 01_..., 06b_..., every lesson


@pytest.mark.parametrize("path", [p for p in KIT_NOTEBOOKS if not p.name.startswith("00_")],
                         ids=lambda p: p.stem)
def test_every_lesson_notebook_has_a_well_formed_exercise(path):
    original = nbformat.read(path, as_version=4)
    exercises = A.find_exercises(original, path.name)
    assert exercises, f"{path.name} has no exercise ('# EXERCISE:' + '# TEST:' cells)"
    assert all(e.exercise_cell is not None for e in exercises)
    _check_student_version(original, A.student_version(original, path.name))


FIRST_LESSON = NOTEBOOKS / "01_event_data.ipynb"


@pytest.mark.clients   # starts a real outside program (see docs/testing.md)
@pytest.mark.skipif(not FIRST_LESSON.exists(), reason="notebook 01 is not there")
def test_real_notebook_with_one_exercise_answered_gets_partial_marks(tmp_path):
    """End to end on a kit notebook (about 15 s): hidden tests restored, one exercise answered."""
    original = nbformat.read(FIRST_LESSON, as_version=4)
    exercises = A.find_exercises(original, FIRST_LESSON.name)
    student = A.student_version(original, FIRST_LESSON.name)
    first = exercises[0]
    student.cells[first.exercise_cell].source = original.cells[first.exercise_cell].source
    report = _grade_against(_write(student, tmp_path / "answered_one.ipynb"), FIRST_LESSON)
    # written answers are left to the instructor (score None); of the tests, only the answered one passes
    expected = {e.name: None if e.kind == "manual" else (e.points if e is first else 0) for e in exercises}
    assert _scores(report) == expected, report.table()


# --------------------------------------------------------------------------- forbid, assert_close
def test_forbid_blocks_every_binding_and_restores_them():
    import openess_lite.events as E
    from openess_lite.events import slice_count

    original = E.slice_count
    namespace = {"slice_count": slice_count, "E": E}
    ev = E.make_events([0, 1, 2], [0, 0, 0], [1, 2, 3], [1, 1, -1])
    answers = {
        "module attribute": lambda: E.slice_count(ev, 1, 3),
        "imported name": lambda: namespace["slice_count"](ev, 1, 3),
    }
    for how, answer in answers.items():
        with pytest.raises(A.ForbiddenCallError, match="openess_lite.events.slice_count"):
            with A.forbid("openess_lite.events.slice_count", namespace=namespace):
                answer()
        assert E.slice_count is original and namespace["slice_count"] is original, how

    def hides_it():
        try:
            return E.slice_count(ev, 1, 3)
        except Exception:
            return ev[:0]

    with pytest.raises(A.ForbiddenCallError, match="hid the error"):
        with A.forbid("openess_lite.events.slice_count", namespace=namespace):
            hides_it()
    # other functions, and the forbidden one outside the block, still work
    with A.forbid("openess_lite.events.slice_count", namespace=namespace):
        assert len(E.slice_time(ev, 0, 10)) == 3
    assert len(E.slice_count(ev, 2, 3)) == 2


def test_forbid_patches_methods_and_refuses_bad_names():
    from openess_lite.datasets import dsec
    original = dsec.EventsH5.index_at
    with pytest.raises(A.ForbiddenCallError, match="EventsH5.index_at"):
        with A.forbid("openess_lite.datasets.dsec.EventsH5.index_at", namespace={}):
            dsec.EventsH5.index_at(None, 0)
    assert dsec.EventsH5.index_at is original
    with pytest.raises(ValueError, match="has no attribute"):
        A.forbid("openess_lite.events.no_such_function", namespace={}).__enter__()
    with pytest.raises(ValueError, match="names a module"):
        A.forbid("openess_lite.events", namespace={}).__enter__()


def test_assert_close_reports_the_largest_difference():
    import numpy as np
    import torch
    A.assert_close(np.ones(3), torch.ones(3))
    with pytest.raises(AssertionError, match=r"max \|difference\| 0.5 at index \(1,\).*1 of 3 entries"):
        A.assert_close(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.5, 3.0]))
    with pytest.raises(AssertionError, match=r"shape \(2,\), expected \(3,\)"):
        A.assert_close(np.ones(2), np.ones(3))
    with pytest.raises(AssertionError, match="loss differs"):
        A.assert_close(torch.tensor(0.0), 0.1, what="loss")


# --------------------------------------------------------------------------- library calls, written answers
_LIBRARY_NB = [
    nbformat.v4.new_code_cell("import numpy as np\nimport openess_lite.events as E\n"
                              "from openess_lite.assignments import assert_close, forbid\n"
                              "ev = E.make_events(np.arange(6), np.zeros(6), [1, 2, 2, 3, 5, 8], [1, -1, 1, 1, -1, 1])"),
    nbformat.v4.new_code_cell("# EXERCISE: count slice\ndef my_slice_count(ev, n, t_end_us):\n"
                              "    ### BEGIN SOLUTION\n"
                              "    end = int(np.searchsorted(ev['t'], t_end_us, side='left'))\n"
                              "    return ev[max(0, end - n):end]\n"
                              "    ### END SOLUTION"),
    nbformat.v4.new_code_cell("# TEST: count slice\n# POINTS: 3\n"
                              "assert len(my_slice_count(ev, 2, 5)) == 2\n"
                              "### BEGIN HIDDEN TESTS\n"
                              "with forbid('openess_lite.events.slice_count', 'openess_lite.events.slice_time'):\n"
                              "    mine = [my_slice_count(ev, n, t) for n, t in ((2, 5), (9, 2), (0, 8))]\n"
                              "for m, (n, t) in zip(mine, ((2, 5), (9, 2), (0, 8))):\n"
                              "    assert np.array_equal(m, E.slice_count(ev, n, t))\n"
                              "### END HIDDEN TESTS"),
    nbformat.v4.new_markdown_cell("**Predict, then check.** How many events does a window of 2 ending at 2 hold?"),
    nbformat.v4.new_markdown_cell("<!-- ANSWER: predict the window -->\n<!-- POINTS: 2 -->\n"
                                  "### BEGIN SOLUTION\nOne: only the event at t = 1 is before 2.\n### END SOLUTION"),
]


def _library_notebook(tmp_path):
    nb = nbformat.v4.new_notebook(cells=copy_cells(_LIBRARY_NB))
    (tmp_path / "src").mkdir(exist_ok=True)
    return _write(nb, tmp_path / "src" / "library.ipynb")


def copy_cells(cells):
    return [nbformat.from_dict(json.loads(json.dumps(c))) for c in cells]


def test_written_answers_are_manual_exercises_in_student_version_and_manifest(tmp_path):
    _library_notebook(tmp_path)
    manifest = A.write_assignments(tmp_path / "out", tmp_path / "src")
    entry = manifest["notebooks"][0]
    kinds = {e["name"]: (e["kind"], e["points"]) for e in entry["exercises"]}
    assert kinds == {"count slice": ("auto", 3.0), "predict the window": ("manual", 2.0)}
    assert (entry["auto_points"], entry["manual_points"], entry["points"]) == (3, 2, 5)
    student = nbformat.read(tmp_path / "out" / "student" / "library.ipynb", as_version=4)
    answer = student.cells[4].source
    assert A.MARKDOWN_STUB in answer and "One: only" not in answer and "<!-- ANSWER:" in answer
    solution = nbformat.read(tmp_path / "out" / "solutions" / "library.ipynb", as_version=4)
    assert solution.cells[4].metadata["nbgrader"] == {
        "grade": True, "grade_id": "predict_the_window", "locked": False, "points": 2.0,
        "schema_version": 3, "solution": True, "task": False}
    assert "by hand" in (tmp_path / "out" / "README.md").read_text()


@pytest.mark.clients   # starts a real outside program (see docs/testing.md)
def test_answer_that_calls_the_library_scores_zero_with_a_clear_reason(tmp_path):
    solution = _library_notebook(tmp_path)
    report = _grade_against(solution, solution)
    assert _scores(report) == {"count slice": 3, "predict the window": None}
    assert report.score == report.total == 3 and report.manual_points == 2
    manual = next(r for r in report.results if r.kind == "manual")
    assert manual.reason.startswith("written answer") and "One: only" in manual.answer
    assert re.search(r"^predict the window\s+2\s+manual", report.table(), re.MULTILINE), report.table()

    for cheat in ("    return E.slice_count(ev, n, t_end_us)",
                  "    return E.slice_time(ev, -1, t_end_us)[-n:] if n else ev[:0]",
                  "    from openess_lite.events import slice_count\n    return slice_count(ev, n, t_end_us)"):
        nb = A.student_version(nbformat.read(solution, as_version=4), solution.name)
        nb.cells[1].source = f"# EXERCISE: count slice\ndef my_slice_count(ev, n, t_end_us):\n{cheat}"
        report = _grade_against(_write(nb, tmp_path / "cheat.ipynb"), solution)
        result = report.results[0]
        assert result.score == 0, (cheat, result)
        assert "calls the library" in result.reason and "openess_lite.events.slice_" in result.reason, result.reason
        assert report.results[1].reason.startswith("not answered")


# --------------------------------------------------------------------------- the kit's exercises
SOURCES = NOTEBOOKS / "src"
PENDING_FORBID = set()  # notebooks whose exercises do not forbid the library yet (none left)


def _source_points(path: Path) -> dict[str, float]:
    """Points per exercise read from a jupytext source with plain regexes (not the module's parser)."""
    points = {}
    for cell in re.split(r"^# %%", path.read_text(), flags=re.MULTILINE)[1:]:
        lines = [line[2:] if line.startswith("# ") else line for line in cell.splitlines()[1:]]
        body = "\n".join(lines) if cell.startswith(" [markdown]") else "\n".join(cell.splitlines()[1:])
        test = re.search(r"^# TEST: (.+?)\s*$", body, re.MULTILINE)
        answer = re.search(r"^<!-- ANSWER: (.+?) -->\s*$", body, re.MULTILINE)
        if cell.startswith(" [markdown]") and answer:
            value = re.search(r"^<!-- POINTS: ([\d.]+) -->", body, re.MULTILINE)
            points[answer.group(1)] = float(value.group(1)) if value else 1.0
        elif not cell.startswith(" [markdown]") and test and body.lstrip().startswith("# TEST:"):
            value = re.search(r"^# POINTS: ([\d.]+)\s*$", body, re.MULTILINE)
            points[test.group(1)] = float(value.group(1)) if value else 1.0
    return points


def test_manifest_points_match_the_points_lines_of_the_sources(tmp_path):
    manifest = A.write_assignments(tmp_path, NOTEBOOKS)
    for entry in manifest["notebooks"]:
        source = SOURCES / (Path(entry["notebook"]).stem + ".py")
        expected = _source_points(source)
        got = {e["name"]: e["points"] for e in entry["exercises"]}
        assert got == expected, entry["notebook"]
        assert entry["points"] == sum(expected.values())
    assert manifest["total_points"] == sum(e["points"] for e in manifest["notebooks"])


@pytest.mark.parametrize("path", [p for p in KIT_NOTEBOOKS if not p.name.startswith("00_")
                                  and p.stem not in PENDING_FORBID], ids=lambda p: p.stem)
def test_every_exercise_is_weighted_and_its_hidden_tests_forbid_the_library(path):
    nb = nbformat.read(path, as_version=4)
    exercises = A.find_exercises(nb, path.name)
    auto = [e for e in exercises if e.kind == "auto"]
    assert any(e.kind == "manual" for e in exercises), f"{path.name} has no 'predict, then check' question"
    for e in auto:
        source = nb.cells[e.test_cell].source
        assert re.search(r"^# POINTS: ", source, re.MULTILINE), f"{e.name}: no '# POINTS:' line"
        hidden = source.split(A.BEGIN_HIDDEN, 1)[1]
        assert "with forbid(" in hidden, f"{e.name}: the hidden tests do not run the answer inside forbid(...)"


def test_instructor_page_lists_every_exercise_with_its_manifest_points(tmp_path):
    manifest = A.write_assignments(tmp_path, NOTEBOOKS)
    expected = {(entry["notebook"].split("_")[0], e["name"], e["kind"], e["points"])
                for entry in manifest["notebooks"] for e in entry["exercises"]}
    page = (NOTEBOOKS / "README.md").read_text()
    rows = re.findall(r"^\| (\d\d\w?) \| [^|]+ \| (.+?) \((auto|manual)\) \| ([\d.]+) \|$", page, re.MULTILINE)
    listed = {(number, name, kind, float(points)) for number, name, kind, points in rows}
    assert listed == expected
    assert "contain the solutions" in page and "openess assignments" in page


@pytest.mark.clients   # starts a real outside program (see docs/testing.md)
@pytest.mark.skipif(not FIRST_LESSON.exists(), reason="notebook 01 is not there")
def test_real_notebook_answer_that_calls_the_library_scores_zero(tmp_path):
    """Notebook 01 end to end: its count-slice exercise answered with ``E.slice_count`` itself."""
    original = nbformat.read(FIRST_LESSON, as_version=4)
    exercises = {e.name: e for e in A.find_exercises(original, FIRST_LESSON.name)}
    cheat = exercises["slice events by count"]
    submission = copy_cells(original.cells)
    submission[cheat.exercise_cell].source = ("# EXERCISE: slice events by count\n"
                                              "def my_slice_count(ev, n, t_end_us):\n"
                                              "    return E.slice_count(ev, n, t_end_us)")
    nb = nbformat.v4.new_notebook(cells=submission, metadata=original.metadata)
    report = _grade_against(_write(nb, tmp_path / "calls_the_library.ipynb"), FIRST_LESSON)
    results = {r.name: r for r in report.results}
    assert results["slice events by count"].score == 0, report.table()
    assert "calls the library" in results["slice events by count"].reason
    assert "openess_lite.events.slice_count" in results["slice events by count"].reason
    assert results["event frame by hand"].score == exercises["event frame by hand"].points, report.table()
    assert results["predict the event rate"].kind == "manual"
