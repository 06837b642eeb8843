"""The commands never write into the kit's bundled data/ folder without the flag that allows it, and
never overwrite or set aside a file at --checkpoint / --export that is not a checkpoint.

Each refusal comes before any work: the function that would do the work is replaced by one that
fails the test if it is called.
"""
import hashlib
from pathlib import Path

import pytest

from openess_lite import DATA_DIR, cli
from openess_lite.commands import guards
from openess_lite.safe_io import ForeignFileError, ProtectedPathError, check_output_path

BUNDLED = sorted(p for p in DATA_DIR.parent.rglob("*") if p.is_file())


def fingerprint() -> dict:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in BUNDLED}


@pytest.fixture(autouse=True)
def bundled_files_untouched():
    before = fingerprint()
    yield
    assert fingerprint() == before, "a bundled file changed"


def no_work(monkeypatch, module, *names):
    """Replace ``module.name`` for each name by a function that fails the test."""
    for name in names:
        monkeypatch.setattr(module, name, lambda *a, **kw: pytest.fail(f"{name} ran before the refusal"))


def refused(argv, match, error=ProtectedPathError):
    with pytest.raises(error, match=match):
        cli.main(argv)


def test_synth_without_out_needs_force(monkeypatch, tmp_path):
    from openess_lite.commands import synth
    no_work(monkeypatch, synth, "build")
    refused(["synth", "--quiet"], r"without --out, the output folder .*data.* add --force")
    refused(["synth", "--out", str(DATA_DIR), "--quiet"], r"--out .*add --force")

    class Reached(Exception):
        pass

    def build(out, **kw):
        raise Reached(out)

    monkeypatch.setattr(synth, "build", build)
    for argv in (["--force"], ["--out", str(tmp_path)]):      # on purpose, or elsewhere: on to the build
        with pytest.raises(Reached):
            cli.main(["synth", "--quiet", *argv])


def test_reproduce_bundle_into_data_only_for_a_complete_run(monkeypatch):
    from openess_lite.commands import reproduce
    no_work(monkeypatch, reproduce, "run", "run_frame_teachers", "bundle_run")
    refused(["reproduce", "--quick", "--bundle"], r"--bundle .*annotation_free.* only 1 seed\(s\) and --quick.*"
                                                  r"at least 3 seeds.*--force")
    refused(["reproduce", "--seeds", "0", "1", "--bundle"], r"only 2 seed\(s\).*--force")
    refused(["reproduce", "--seeds", "0", "1", "2", "--steps", "100", "--bundle"], r"--steps 100.*--force")
    runs, bundles = [], []
    monkeypatch.setattr(reproduce, "run", lambda *a, **kw: runs.append(kw["seeds"]))
    monkeypatch.setattr(reproduce, "bundle_run", lambda out, dest: bundles.append(dest) or [])
    assert cli.main(["reproduce", "--seeds", "0", "1", "2", "--bundle"]) == 0          # the complete run
    assert cli.main(["reproduce", "--quick", "--bundle", "--force"]) == 0               # on purpose
    assert runs == [[0, 1, 2], None] and len(bundles) == 2


def test_exports_into_data_need_force(monkeypatch, tmp_path):
    from openess_lite.commands import reproduce, train_frame_teacher, train_recon, train_teacher
    no_work(monkeypatch, reproduce, "run")
    refused(["reproduce", "--quick", "--export", str(DATA_DIR / "openess_voxel.pt")], r"--export .*openess_voxel.pt"
                                                                                      r".*add --force")
    no_work(monkeypatch, train_teacher, "train_teacher", "card_results")
    refused(["train-teacher", "--steps", "1", "--out-dir", str(tmp_path), "--export"], r"--export .*--force")
    refused(["train-teacher", "--card"], r"--card .*--force")
    no_work(monkeypatch, train_frame_teacher, "train_frame_teacher", "build_bank", "measure_card")
    refused(["train-frame-teacher", "--steps", "1", "--out-dir", str(tmp_path), "--export"],
            r"--export .*frame_teacher_ssl.pt.*--force")
    refused(["train-frame-teacher", "--card"], r"--card .*FRAME_TEACHER_CARD.md.*--force")
    no_work(monkeypatch, train_recon, "train_recon_net")
    refused(["train-recon", "--minutes", "0.01"], r"--out \(default data/synthetic/recon_net.pt\).*--force")
    runs = []
    monkeypatch.setattr(reproduce, "run", lambda *a, **kw: runs.append(kw["export"]))
    assert cli.main(["reproduce", "--quick", "--export", str(tmp_path / "m.pt")]) == 0     # elsewhere: fine
    assert runs == [str(tmp_path / "m.pt")]


def test_checkpoint_or_export_that_is_not_a_checkpoint_is_refused_before_work(monkeypatch, toy_splits, tmp_path):
    """A split, a text file or a folder at --checkpoint / --export: refused, even with --force, and
    the file is neither renamed to .corrupt nor overwritten."""
    from openess_lite.commands import reproduce, train
    no_work(monkeypatch, train, "train", "build_cache", "StreamingDistillData")
    no_work(monkeypatch, reproduce, "run")
    split = Path(toy_splits["train"])
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    before = split.read_bytes()
    for target, kind in ((split, "an HDF5 file"), (notes, "a text file")):
        for force in ([], ["--force"]):
            refused(["train", "--data", str(split), "--checkpoint", str(target), *force],
                    rf"--checkpoint .*{target.name} is {kind}.*not a checkpoint", ForeignFileError)
            refused(["reproduce", "--quick", "--export", str(target), *force],
                    rf"--export .*{target.name} is {kind}", ForeignFileError)
    refused(["train", "--data", str(split), "--checkpoint", str(tmp_path)], r"--checkpoint .* is a folder", ValueError)
    refused(["reproduce", "--quick", "--export", str(tmp_path)], r"--export .* is a folder", ValueError)
    assert split.read_bytes() == before and notes.read_text() == "mine\n"
    assert not list(tmp_path.glob("*.corrupt")) and not list(split.parent.glob("*.corrupt"))


def test_check_output_path():
    check_output_path(None, what="--out")
    check_output_path(DATA_DIR / "x.pt", what="--export", force=True, checkpoint=True)     # --force: allowed
    with pytest.raises(ProtectedPathError, match="add --force") as err:
        check_output_path(DATA_DIR.parent / "new" / "x.json", what="--out")
    assert isinstance(err.value, PermissionError)
    with pytest.raises(ForeignFileError, match="is a file, not a folder"):
        check_output_path(DATA_DIR / "train.h5", what="--out", folder=True, force=True)


def test_every_command_has_its_outputs_listed():
    assert set(guards.OUTPUTS) == set(cli.COMMANDS)
