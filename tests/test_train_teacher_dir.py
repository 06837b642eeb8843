"""``openess train --teacher-dir``: the streaming trainer builds its default caches from a teacher
dir's backbones (the tiny random stand-ins of ``tests/test_frozen_teachers_real.py``), not the bundled ones."""
import json

import pytest

from openess_lite import cache as C
from openess_lite import cli
from openess_lite.safe_io import file_sha256

from test_frozen_teachers_real import patch_registry, teacher_dir, tiny_registry  # noqa: F401  (fixtures)


def test_train_builds_its_caches_from_the_teacher_dir(tiny_registry, toy_splits, tmp_path, monkeypatch):
    monkeypatch.setenv("OPENESS_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "run.json"
    assert cli.main(["train", "--data", str(toy_splits["train"]), "--test", str(toy_splits["test"]),
                     "--teacher-dir", str(tiny_registry["dir"]), "--method", "dense_teacher", "--steps", "2",
                     "--batch-size", "2", "--no-progress", "--out", str(out)]) == 0
    caches = {p.name.split("-")[0]: p for p in (tmp_path / "cache").glob("*.teacher_cache.h5")}
    assert sorted(caches) == ["test", "train"]
    for path in caches.values():          # each split's cache is the real teachers' one, not the bundled one
        assert "-real-" in path.name
        teachers = C.read_provenance(path)["teachers"]
        for role in ("maskclip", "dense_teacher"):
            assert teachers[role]["sha256"] == file_sha256(tiny_registry["files"][role])
    record = json.loads(out.read_text())
    assert len(record["history"]) == 2 and "miou" in record["metrics"]


def test_teacher_dir_with_a_given_cache_file_is_refused(tiny_registry, toy_splits, tmp_path):
    with pytest.raises(ValueError, match="cannot apply to a given --cache"):
        cli.main(["train", "--data", str(toy_splits["train"]), "--cache", str(tmp_path / "x.h5"),
                  "--teacher-dir", str(tiny_registry["dir"]), "--steps", "1", "--no-progress"])
