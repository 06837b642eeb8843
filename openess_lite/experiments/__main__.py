"""``python -m openess_lite.experiments``: the annotation-efficient study (the same options as
``openess reproduce --protocol efficient``; see :mod:`openess_lite.experiments.study`)."""
import argparse
import sys

from .study import configure_parser, main

if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        prog="python -m openess_lite.experiments",
        description="the annotation-efficient study: linear probing, label budgets, ablations")
    configure_parser(parser)
    sys.exit(main(parser.parse_args()))
