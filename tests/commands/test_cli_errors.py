"""A command's error is one line, ``openess CMD: error: <cause>; <remedy>``, exit status 2; the
traceback only behind ``openess --debug`` or ``OPENESS_DEBUG=1``; a bug keeps its traceback."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from openess_lite import cli
from openess_lite.commands import synth

ROOT = Path(__file__).resolve().parents[2]


def openess(*argv, env=None, cwd=None):
    """``python -m openess_lite.cli ARGV`` as a program (the console script's path): (status, stderr)."""
    full_env = {k: v for k, v in os.environ.items() if k != "OPENESS_DEBUG"}
    full_env.update(PYTHONPATH=str(ROOT), **(env or {}))
    done = subprocess.run([sys.executable, "-m", "openess_lite.cli", *argv], capture_output=True, text=True,
                          env=full_env, cwd=cwd, timeout=300)
    return done.returncode, done.stderr


@pytest.mark.clients   # starts a real outside program (see docs/testing.md)
def test_a_refused_command_prints_one_line_and_exits_2(tmp_path):
    code, err = openess("reproduce", "--quick", "--data", str(tmp_path / "missing.h5"), "--out", str(tmp_path / "r"))
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("openess reproduce: error: ") and "missing.h5" in lines[0]
    code, err = openess("synth", "--quiet")                              # a refusal with its remedy
    assert code == 2 and err.strip().splitlines() == [err.strip()] and err.strip().endswith("or write somewhere else")
    assert "add --force" in err


@pytest.mark.clients   # starts a real outside program (see docs/testing.md)
def test_debug_shows_the_traceback(tmp_path):
    for argv, env in ((["--debug", "synth", "--quiet"], None), (["synth", "--quiet", "--debug"], None),
                      (["synth", "--quiet"], {"OPENESS_DEBUG": "1"})):
        code, err = openess(*argv, env=env)
        assert code == 1 and "Traceback (most recent call last)" in err and "ProtectedPathError" in err, err


def test_called_from_python_the_error_is_raised():
    from openess_lite.safe_io import ProtectedPathError
    with pytest.raises(ProtectedPathError):
        cli.main(["synth", "--quiet"])
    assert cli.main(["synth", "--quiet"], one_line_errors=True) == 2


def test_a_bug_keeps_its_traceback(monkeypatch, capsys):
    """A ValueError from deep inside numpy (not raised by the kit) or any other exception is a bug:
    it is not dressed up as a one-line refusal."""
    def buggy(out, **kw):
        np.zeros(3).reshape(2, 2)                                       # numpy's ValueError

    monkeypatch.setattr(synth, "build", buggy)
    with pytest.raises(ValueError, match="reshape"):
        cli.main(["synth", "--quiet", "--force"], one_line_errors=True)
    monkeypatch.setattr(synth, "build", lambda out, **kw: {}["missing"])
    with pytest.raises(KeyError):
        cli.main(["synth", "--quiet", "--force"], one_line_errors=True)


def test_operating_system_errors_get_a_remedy():
    line = cli.error_line("train", PermissionError(13, "Permission denied", "/results/run.json"))
    assert line == ("openess train: error: /results/run.json: permission denied; check that you may read or "
                    "write there, or choose another path")
    full = cli.error_line("reproduce", OSError(28, "No space left on device", "cache/x.h5"))
    assert full.endswith("no space left on device; free some disk space and rerun the same command (finished work "
                         "is kept)")
    assert cli.is_kit_error(OSError(28, "No space left on device")) and not cli.is_kit_error(OSError("h5py"))
    kit = ValueError("sample file x.h5 is inconsistent;\n  re-create it")
    assert cli.error_line("train", kit) == "openess train: error: sample file x.h5 is inconsistent; re-create it"


def test_ctrl_c_keeps_its_one_line_and_130(monkeypatch, capsys):
    def interrupted(out, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(synth, "build", interrupted)
    assert cli.main(["synth", "--quiet", "--force"], one_line_errors=True) == 130
    assert capsys.readouterr().err.strip().startswith("openess synth: interrupted ")
