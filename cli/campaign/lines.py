"""Lines of action definitions against lines of Reaction Templates (the RT paper's re-use claim).

Action definitions are what the planner knows of each action: the PDDL domain
(``services/planner/domain/*.pddl``), the numbers of its geometric templates
(``domain/templates.toml``) and the templates' code (``services/planner/templates/*.py``).
RT files are ``services/reactivity/library/*.yaml``. A line counts when it
is not blank and not a comment (``;`` in PDDL, ``#`` in TOML, YAML and Python;
in Python, docstrings and other bare strings too).
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

__all__ = ["ACTION_FILES", "RT_FILES", "count", "count_file"]

ROOT = Path(__file__).resolve().parents[2]
ACTION_FILES = (
    "services/planner/domain/*.pddl",
    "services/planner/domain/templates.toml",
    "services/planner/templates/*.py",
)
RT_FILES = ("services/reactivity/library/*.yaml",)
_COMMENT = {".pddl": ";", ".toml": "#", ".yaml": "#", ".yml": "#", ".py": "#"}


def _bare_string_lines(source: str) -> set[int]:
    """Line numbers of docstrings and other bare string statements of a Python source."""
    lines: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        if (
            isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str)
        ):
            lines.update(range(node.lineno, (node.end_lineno or node.lineno) + 1))
    return lines


def count_file(path: Path) -> int:
    """Non-blank, non-comment lines of one file."""
    text = path.read_text()
    comment = _COMMENT.get(path.suffix, "#")
    skip = _bare_string_lines(text) if path.suffix == ".py" else set()
    return sum(
        1
        for number, line in enumerate(text.splitlines(), 1)
        if line.strip() and not line.strip().startswith(comment) and number not in skip
    )


def _counted(patterns: tuple[str, ...], root: Path) -> dict[str, Any]:
    files = {
        str(p.relative_to(root)): count_file(p) for pattern in patterns for p in sorted(root.glob(pattern))
    }
    return {"lines": sum(files.values()), "files": files}


def count(root: Path = ROOT) -> dict[str, Any]:
    """``actions`` and ``rts``, each with its total ``lines`` and per file; ``rt_per_action_line``."""
    actions, rts = _counted(ACTION_FILES, root), _counted(RT_FILES, root)
    ratio = rts["lines"] / actions["lines"] if actions["lines"] else None
    return {"actions": actions, "rts": rts, "rt_per_action_line": None if ratio is None else round(ratio, 4)}
