"""The ``rtamp`` command line.

MuJoCo picks its OpenGL backend when it is first imported, and several commands import it (through the
twin's scenes) before ``rtamp twin snapshot`` renders: the offscreen backend is chosen here, first.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
