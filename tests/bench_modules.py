"""Loading a script of ``benchmarks/`` in a test, and comparing its sentences with README's.

``benchmarks/`` is not a package (each script runs on its own), so the tests that check a bundled
results file against README load the script that wrote it by file path.
"""
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"


def load_bench_module(name: str):
    """``benchmarks/<name>.py`` imported as module ``name`` (run afresh on every call).

    ``benchmarks/`` is on ``sys.path`` while it runs, so a script may import the modules beside it
    (``bench_memory`` imports ``paper_fixture``); it is taken off again afterwards.
    """
    path = BENCHMARKS / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(f"no benchmark script {path}")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(BENCHMARKS))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARKS))
    return module


def squash(text: str) -> str:
    """``text`` with every run of whitespace made one space: README wraps its lines, so compare words."""
    return " ".join(text.split())
