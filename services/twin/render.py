"""Offscreen pictures of the twin for reports and READMEs.

Rendering uses MuJoCo's EGL backend, which works on these CPU-only machines
(Mesa's software EGL); it has to be chosen before ``mujoco`` is first imported,
so this module sets ``MUJOCO_GL`` unless the user already did.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

__all__ = ["render"]


def render(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    width: int = 960,
    height: int = 720,
    azimuth: float = 160.0,
    elevation: float = -25.0,
    distance_scale: float = 1.2,
) -> np.ndarray:
    """An RGB image (height x width x 3, uint8) of ``data``, framed on the model's extent."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = model.stat.center
    camera.distance = model.stat.extent * distance_scale
    camera.azimuth, camera.elevation = azimuth, elevation
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera)
        return renderer.render()
