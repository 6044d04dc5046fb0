"""Where the detector's files go by default (``runs/`` is not versioned).

A module of paths and names alone, so the command line shows these defaults, and the service and the
commands agree on them, without importing torch: a detector without a model never imports it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

__all__ = [
    "DATA_DIR",
    "DEFAULT_DATA",
    "DEFAULT_DEMOS",
    "DEFAULT_SOURCE",
    "MODEL_DIR",
    "PRETRAINED_FILE",
    "Source",
]

MODEL_DIR = Path("runs/detector/model")
"""The model directory ``rtamp detector train`` writes and the detector service, ``rtamp detector eval``
and ``rtamp lfd run`` read (its layout: :mod:`services.detector.bundle`)."""
DATA_DIR = Path("runs/detector/data")
"""Where the datasets go."""
DEFAULT_DATA = DATA_DIR / "random"
"""Where ``rtamp detector collect`` writes by default."""
DEFAULT_DEMOS = DATA_DIR / "demos"
"""Where ``rtamp detector demos`` writes by default."""
PRETRAINED_FILE = "detect.pt"
"""The one file a model directory must hold: the pre-trained Detect Model."""

Source = Literal["demos", "executions", "scratch"]
DEFAULT_SOURCE: Source = "executions"
"""Which fine-tuned models judge unless told: the executions', the only ones that pass eval's targets
(README, Measured); the seed's are ``demos``."""
