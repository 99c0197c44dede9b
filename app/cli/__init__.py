"""The ``iagf-sa`` command line and its subcommands (``app.cli.main:main`` is the entry point)."""
