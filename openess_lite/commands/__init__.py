"""The command layer: one module per ``openess`` sub-command (or family of sub-commands).

Each module holds only command-line code: ``configure_parser(parser)`` adds the options and
``main(args)`` turns them into one call of the library function that does the work. No library
module outside this package parses arguments. ``openess_lite.cli`` maps each command name to
its module here and imports only the one you type, so ``openess --help`` is instant.
"""
