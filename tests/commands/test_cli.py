"""The `openess` command dispatches to the module of each sub-command."""
import ast
import importlib
import importlib.util
from pathlib import Path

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


def test_command_line_code_lives_in_the_command_layer():
    """Every ``configure_parser`` is in ``openess_lite/commands/`` and every command module there
    is wired into ``COMMANDS`` (``subsample`` and ``options`` hold options several of them share,
    ``validate`` the checks they all run before any work, ``guards`` the check of every command's outputs)."""
    package = Path(cli.__file__).parent
    outside = sorted(".".join(("openess_lite", *p.relative_to(package).with_suffix("").parts))
                     for p in package.rglob("*.py") if p.parent.name != "commands"
                     and any(isinstance(n, ast.FunctionDef) and n.name == "configure_parser"
                             for n in ast.walk(ast.parse(p.read_text()))))
    assert outside == [], f"command-line code outside openess_lite/commands/: {outside}"
    wired = {module for module, _ in cli.COMMANDS.values()}
    commands = {f"openess_lite.commands.{p.stem}" for p in (package / "commands").glob("*.py")
                if p.stem not in ("__init__", "subsample", "options", "validate", "guards")}
    assert commands <= wired


def test_python_m_experiments_lists_the_commands_and_translates_an_old_one(capsys):
    experiments_main = importlib.import_module("openess_lite.experiments.__main__")
    assert experiments_main.main([]) == 0
    out = capsys.readouterr().out
    assert "openess reproduce --protocol efficient" in out and "openess efficient-study" in out
    for command, _ in experiments_main.EXPERIMENT_COMMANDS:     # every command listed exists
        words = command.split()
        if words[0] == "openess":
            assert words[1] in cli.COMMANDS
        else:
            assert importlib.util.find_spec(words[-1]) is not None
    assert experiments_main.main(["--out", "results/efficient", "--from-end"]) == 2
    assert "openess efficient-study --out results/efficient --from-end" in capsys.readouterr().err
