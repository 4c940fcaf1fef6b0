"""Subcommands of the ``annieway`` command line, one module each."""
