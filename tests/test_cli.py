"""The `openess` command dispatches to the module of each sub-command."""
import importlib

import pytest
import torch

from openess_lite import cli


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert name in out


def test_unknown_command_is_refused(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["no-such-command"])
    assert exit_info.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_every_command_module_provides_parser_and_main(name):
    module = importlib.import_module(cli.COMMANDS[name][0])
    assert callable(module.configure_parser) and callable(module.main)


def test_reproduce_protocol_efficient_runs_the_annotation_efficient_study(monkeypatch, tmp_path):
    from openess_lite.commands import reproduce

    calls = []
    monkeypatch.setattr(reproduce, "run_efficient", lambda out, data, **kw: calls.append((out, data, kw)))
    monkeypatch.setattr(reproduce, "run", lambda *a, **kw: pytest.fail("the zero-shot job must not run"))
    assert cli.main(["reproduce", "--protocol", "efficient", "--quick", "--out", str(tmp_path)]) == 0
    assert calls == [(str(tmp_path), "synthetic", {"quick": True, "test": None, "progress": True,
                                                   "teacher_dir": None, "e2vid_checkpoint": None,
                                                   "device": torch.device("cpu"), "amp": False, "workers": 0})]
