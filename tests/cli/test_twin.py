"""``rtamp twin snapshot`` renders a scene offscreen to a PNG."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from matplotlib import image

RTAMP = str(Path(sys.executable).parent / "rtamp")
ENV = {**os.environ, "COLUMNS": "400"}


def test_snapshot_writes_a_png_of_the_scene(tmp_path):
    out = tmp_path / "coaster.png"
    args = [RTAMP, "twin", "snapshot", "coaster", "-o", str(out), "--width", "320", "--height", "240"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120, env=ENV, check=False)
    assert done.returncode == 0, done.stderr
    picture = image.imread(out)
    assert picture.shape[:2] == (240, 320)
    assert picture.std() > 0.05, "the picture shows something, not a blank frame"


def test_snapshot_of_an_unknown_scene_names_the_scenes(tmp_path):
    args = [RTAMP, "twin", "snapshot", "moon", "-o", str(tmp_path / "x.png")]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120, env=ENV, check=False)
    assert done.returncode != 0
    assert "moon" in done.stderr and "coaster" in done.stderr
