"""A Pinocchio-only copy of an MJCF model, shaped so Pinocchio's MJCF reader sees what MuJoCo sees.

Pinocchio's reader parses only the first top-level body of the world, drops the
pose of a top-level fixed body, and fails on keyframes that no longer fit the
model. The copy therefore starts from MuJoCo's own ``MjSpec.to_xml`` (includes
and defaults already resolved by MuJoCo), wraps every top-level body and site
under one root body at identity, drops free-jointed bodies (objects, not robot)
and keyframes, and makes the asset directories absolute so the copy can live
anywhere. Geoms that neither collide nor are collided with (``contype`` and
``conaffinity`` 0: what a viewer draws) are left out, with the meshes only they
use: Pinocchio builds the kinematic and collision models alone, the bodies'
inertials are stated, and those meshes are nine tenths of the vertices MuJoCo
would otherwise process on every start (about a second of each process that
builds kinematics).

``to_xml`` writes six significant digits, so every number that kinematics depends
on (body poses, joint positions, axes and ranges, site poses) is rewritten from
the model MuJoCo compiles, at full precision: Pinocchio reads what MuJoCo
simulates, not a rounded copy. The spec must hold no ``<frame>`` elements (a
robot's own spec does not; frames appear in the scene it is attached to).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["ROOT_BODY", "normalised_mjcf"]

ROOT_BODY = "pinocchio_root"
_ASSET_DIRS = ("meshdir", "texturedir", "assetdir")
_ALTERNATIVE_ORIENTATIONS = ("euler", "axisangle", "xyaxes", "zaxis")


def normalised_mjcf(spec: mujoco.MjSpec, model_dir: Path) -> str:
    """MJCF text of ``spec`` for Pinocchio; relative asset paths are taken from ``model_dir``.

    ``spec`` loses its drawn-only geoms and meshes: pass a fresh one."""
    _drop_drawn_only(spec)
    model = spec.compile()
    root = ET.fromstring(spec.to_xml())
    _absolute_asset_dirs(root, model_dir)
    root.find("compiler").set("angle", "radian")
    for keyframe in root.findall("keyframe"):
        root.remove(keyframe)
    worldbody = root.find("worldbody")
    if worldbody is None:
        raise ValueError("MJCF has no <worldbody>")
    if worldbody.find(".//frame") is not None:
        raise ValueError("MJCF holds <frame> elements; normalise the robot's own spec, not a scene")
    _copy_compiled_numbers(worldbody, model)
    _wrap_under_root(worldbody)
    return ET.tostring(root, encoding="unicode")


def _drop_drawn_only(spec: mujoco.MjSpec) -> None:
    """Delete the geoms that take part in no contact, and the meshes no other geom uses."""
    drawn = [geom for geom in spec.geoms if geom.contype == 0 and geom.conaffinity == 0]
    kept_meshes = {geom.meshname for geom in spec.geoms if geom.contype or geom.conaffinity}
    for geom in drawn:
        spec.delete(geom)
    for mesh in list(spec.meshes):
        if mesh.name not in kept_meshes:
            spec.delete(mesh)


def _absolute_asset_dirs(root: ET.Element, model_dir: Path) -> None:
    """Point ``meshdir``/``texturedir``/``assetdir`` at absolute paths (``model_dir`` when absent)."""
    compiler = root.find("compiler")
    if compiler is None:
        compiler = ET.SubElement(root, "compiler")
    for attribute in _ASSET_DIRS:
        relative = compiler.get(attribute)
        if relative is not None or attribute == "meshdir":
            compiler.set(attribute, str((model_dir / (relative or ".")).resolve()))


def _copy_compiled_numbers(worldbody: ET.Element, model: mujoco.MjModel) -> None:
    """Write MuJoCo's compiled body, joint and site numbers over ``to_xml``'s rounded ones.

    Bodies are numbered depth-first in document order, joints and sites in order
    within their body, so elements and ids pair up; names are checked on the way.
    """
    _copy_sites(worldbody, 0, model)
    for body_id, body in enumerate(worldbody.iter("body"), start=1):
        _check_name(body, model.body(body_id).name, "body")
        _set(body, pos=model.body_pos[body_id], quat=model.body_quat[body_id])
        for attribute in _ALTERNATIVE_ORIENTATIONS:
            body.attrib.pop(attribute, None)
        first = model.body_jntadr[body_id]
        for joint_id, joint in enumerate(body.findall("joint"), start=first):
            _check_name(joint, model.joint(joint_id).name, "joint")
            _set(joint, pos=model.jnt_pos[joint_id], axis=model.jnt_axis[joint_id])
            if model.jnt_limited[joint_id]:
                _set(joint, range=model.jnt_range[joint_id])
        _copy_sites(body, body_id, model)


def _copy_sites(parent: ET.Element, body_id: int, model: mujoco.MjModel) -> None:
    """Compiled poses onto the sites directly inside ``parent`` (the body ``body_id``)."""
    site_ids = np.flatnonzero(model.site_bodyid == body_id)
    for site_id, site in zip(site_ids, parent.findall("site"), strict=True):
        _check_name(site, model.site(int(site_id)).name, "site")
        _set(site, pos=model.site_pos[site_id], quat=model.site_quat[site_id])
        for attribute in _ALTERNATIVE_ORIENTATIONS:
            site.attrib.pop(attribute, None)


def _check_name(element: ET.Element, compiled: str, kind: str) -> None:
    name = element.get("name")
    if name is not None and name != compiled:
        raise ValueError(f"{kind} {name!r} pairs with compiled {kind} {compiled!r}: element order differs")


def _set(element: ET.Element, **values: np.ndarray) -> None:
    """Set attributes to space-separated shortest round-trip decimals (exact doubles)."""
    for attribute, value in values.items():
        element.set(attribute, " ".join(repr(float(v)) for v in value))


def _wrap_under_root(worldbody: ET.Element) -> None:
    """Move top-level bodies and sites under one fixed body at identity; drop free-jointed bodies."""
    wrapper = ET.Element("body", {"name": ROOT_BODY})
    for child in list(worldbody):
        if child.tag not in ("body", "site"):
            continue
        worldbody.remove(child)
        if not _is_free(child):
            wrapper.append(child)
    worldbody.append(wrapper)


def _is_free(body: ET.Element) -> bool:
    """A body whose own joint is free floats: an object in the scene, not part of the robot."""
    if body.find("freejoint") is not None:
        return True
    return any(joint.get("type") == "free" for joint in body.findall("joint"))
