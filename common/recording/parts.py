"""How the files of one rotated recording are named: ``name.mcap``, ``name.001.mcap``, ...

The first part keeps the name the recorder was given, so a tool that waits for
``name.mcap`` finds it whether or not rotation is on; later parts put a
three-digit number before the suffix (four digits from the thousandth on).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["SUFFIX", "part_path", "parts"]

SUFFIX = ".mcap"


def part_path(first: Path, index: int) -> Path:
    """The path of part ``index`` (0 is ``first`` itself) of the recording that starts at ``first``."""
    if index == 0:
        return first
    stem = first.name.removesuffix(SUFFIX)
    return first.with_name(f"{stem}.{index:03d}{SUFFIX}")


def parts(first: Path) -> list[Path]:
    """Every part of the recording that starts at ``first`` that exists, in order."""
    found: list[Path] = []
    while (path := part_path(first, len(found))).is_file():
        found.append(path)
    return found
