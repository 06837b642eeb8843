"""The ReconNet recipe's old module name: everything here is :mod:`openess_lite.recipes.recon_net`'s."""
# MERGE-ALIAS: remove after merge (cli.py's COMMANDS names this module for train-recon)
from .recon_net import *  # noqa: F401,F403
from .recon_net import __all__  # noqa: F401
