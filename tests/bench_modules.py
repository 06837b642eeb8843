"""Loading a script of ``benchmarks/`` or ``docs/`` in a test.

Neither folder is a package (each script runs on its own), so the tests load a script by file path.
"""
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
DOCS = ROOT / "docs"


def load_bench_module(name: str, folder: Path = BENCHMARKS):
    """``benchmarks/<name>.py`` (or ``folder/<name>.py``) imported as module ``name`` (run afresh on every call).

    ``folder`` is on ``sys.path`` while it runs, so a script may import the modules beside it
    (``bench_memory`` imports ``paper_fixture``, ``docs/build.py`` imports ``prose``); it is taken off
    again afterwards.
    """
    path = folder / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(f"no script {path}")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(folder))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(folder))
    return module


def load_docs_module(name: str):
    """``docs/<name>.py`` (``build`` or ``prose``) imported as module ``name``."""
    return load_bench_module(name, DOCS)


def squash(text: str) -> str:
    """``text`` with every run of whitespace made one space: README wraps its lines, so compare words."""
    return " ".join(text.split())
