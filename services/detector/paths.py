"""Where the detector's files go by default (``runs/`` is not versioned).

A module of paths alone, so the command line shows these defaults, and the service and the commands
agree on them, without importing torch.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DATA_DIR", "DEFAULT_DATA", "DEFAULT_DEMOS", "MODEL_DIR"]

MODEL_DIR = Path("runs/detector/model")
"""The model directory ``rtamp detector train`` writes and the detector service, ``rtamp detector eval``
and ``rtamp lfd run`` read (its layout: :mod:`services.detector.bundle`)."""
DATA_DIR = Path("runs/detector/data")
"""Where the datasets go."""
DEFAULT_DATA = DATA_DIR / "random"
"""Where ``rtamp detector collect`` writes by default."""
DEFAULT_DEMOS = DATA_DIR / "demos"
"""Where ``rtamp detector demos`` writes by default."""
