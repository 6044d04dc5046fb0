"""``rtamp detector eval``: the detector's benchmark on held-out executions (issue 8, "Evaluation").

:mod:`.benchmark` judges each held-out execution with every method and scores them; :mod:`.command` is
the typer command. Like :mod:`cli.detector.collect`, this namespace stays light (the command line
imports it at start): torch is imported when the command runs.
"""

from cli.detector.collect import DATA_DIR

__all__ = ["DEFAULT_TEST"]

DEFAULT_TEST = DATA_DIR / "test"
"""Where the held-out executions are collected by default."""
