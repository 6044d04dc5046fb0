"""How the files of one rotated recording are named: ``name.mcap``, ``name.001.mcap``, ...

The first part keeps the name the recorder was given, so a tool that waits for
``name.mcap`` finds it whether or not rotation is on; later parts put a
three-digit number before the suffix (four digits from the thousandth on).
Retention deletes the oldest parts first, so the parts left of a long
recording may start at any number.
"""

from __future__ import annotations

import re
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
    """Every part of the recording that starts at ``first`` that still exists, in order."""
    numbered = re.compile(rf"{re.escape(first.name.removesuffix(SUFFIX))}\.(\d{{3,}}){re.escape(SUFFIX)}")
    found = {0: first} if first.is_file() else {}
    if first.parent.is_dir():
        for path in first.parent.iterdir():
            match = numbered.fullmatch(path.name)
            if match and path.is_file() and part_path(first, int(match[1])) == path:
                found[int(match[1])] = path
    return [found[index] for index in sorted(found)]
