"""A detector without a model never imports torch: torch's import is most of a detector's start."""

from __future__ import annotations

import json
import subprocess
import sys

PROBE = """
import json, sys
from services.detector.judge import Judge, JudgeConfig
from services.detector.service import DetectorService, load_model_dir
bundle, why = load_model_dir({model!r}, "openarm")
Judge(bundle, JudgeConfig("sim", "executions", 0.1))
print(json.dumps({{"torch": "torch" in sys.modules, "why": why}}))
"""


def test_a_detector_without_a_model_judges_nothing_and_imports_no_torch(tmp_path):
    probe = PROBE.format(model=str(tmp_path / "no-model"))
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout.splitlines()[-1])
    assert found["why"].startswith("no model:") and found["torch"] is False
