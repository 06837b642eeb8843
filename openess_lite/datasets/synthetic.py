"""The synthetic split's old module name: everything here is :mod:`openess_lite.datasets.synthetic_split`'s."""
# MERGE-ALIAS: remove after merge (datasets/splits.py, recipes/teacher.py and README.md import from here)
from .synthetic_split import *  # noqa: F401,F403
from .synthetic_split import __all__  # noqa: F401
