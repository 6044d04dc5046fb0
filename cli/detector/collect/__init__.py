"""The detector's data: random executions in the twin, labelled and judged, and demonstrations.

Offline tooling run by ``rtamp detector collect`` / ``rtamp detector demos``, not part of the detector
process: it runs the twin, executor and planner together in one process (:mod:`cli.loop`), so it lives
with the command line (which may compose services; a service imports no other's package). Read a dataset
with :func:`.store.load_dataset` and demonstrations with :func:`.store.load_demos`. This package's own
namespace stays light (the command line imports it to show its defaults): the modules are imported by
name.
"""

from services.detector.paths import DATA_DIR, DEFAULT_DATA, DEFAULT_DEMOS

__all__ = ["DATA_DIR", "DEFAULT_DATA", "DEFAULT_DEMOS"]
