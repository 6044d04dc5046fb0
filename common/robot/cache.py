"""The Pinocchio copy of a robot's MJCF, normalised once per set of inputs and kept on disk.

Normalising (:mod:`common.robot.normalise`) needs MuJoCo: its import and one
compile of the robot cost each process that builds kinematics about half a
second, at every start, for a text that changes only when its inputs do. The
text is therefore cached under a key of everything it is made from: the robot's
description (its arms, servos and grasp sites), the code that makes the spec
and normalises it, the vendor distribution's version, place and file record
(its MJCF and meshes, with their hashes, as pip installed them) and MuJoCo's
version. A changed input is a new key, so an entry is never stale; entries are
written whole (a temporary file renamed over), so processes starting at once
race harmlessly. Where the folder cannot be written, the text is made anew and
the start goes on.

The folder is ``$RTAMP_CACHE_DIR``, else ``$XDG_CACHE_HOME/reactive-tamp``,
else ``~/.cache/reactive-tamp``.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import logging
import os
import tempfile
from pathlib import Path

from common.robot import description as description_module
from common.robot.description import RobotDescription

__all__ = ["cache_dir", "cache_key", "normalised_robot_mjcf"]

log = logging.getLogger(__name__)

_NORMALISER = Path(__file__).with_name("normalise.py")


def cache_dir() -> Path:
    """Where cached robot models live (see the module's docstring)."""
    explicit = os.environ.get("RTAMP_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "reactive-tamp"


def cache_key(desc: RobotDescription) -> str:
    """A hash of every input of ``desc``'s normalised MJCF."""
    vendor = importlib.metadata.distribution(desc.mjcf_package)
    digest = hashlib.sha256()
    for part in (
        repr(desc),
        Path(description_module.__file__).read_text(),
        _NORMALISER.read_text(),
        f"{desc.mjcf_package}=={vendor.version} at {vendor.locate_file('')}",
        vendor.read_text("RECORD") or "",
        f"mujoco=={importlib.metadata.version('mujoco')}",
    ):
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:32]


def normalised_robot_mjcf(desc: RobotDescription) -> str:
    """``desc``'s MJCF normalised for Pinocchio, from the cache when its inputs are unchanged."""
    path = cache_dir() / "robots" / f"{desc.name}-{cache_key(desc)}.xml"
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError):
        pass
    from common.robot.normalise import normalised_mjcf

    text = normalised_mjcf(desc.spec(), desc.mjcf_path.parent)
    _write_whole(path, text)
    return text


def _write_whole(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a renamed temporary file; a folder that refuses is logged."""
    written = ""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".tmp", delete=False) as tmp:
            written = tmp.name
            tmp.write(text)
        os.replace(written, path)
    except OSError as error:
        if written:
            Path(written).unlink(missing_ok=True)
        log.warning("robot model not cached (%s); it is normalised again at every start", error)
