"""Batched pose arithmetic on columns: a batch of poses is seven 1-D arrays ``x, y, z, qw, qx, qy, qz``.

Columns rather than ``(N, 7)`` rows because every operation is then a plain
element-wise ufunc: cheap for a handful of monitors (no stacking, no
transposes) and for a thousand alike. Quaternions are Hamilton ``(w, x, y,
z)``, as MuJoCo.
"""

from __future__ import annotations

import numpy as np

from common.messages import Pose, Quat, Vec3

__all__ = [
    "Columns",
    "angle_between",
    "columns",
    "compose",
    "distance",
    "distances",
    "offset",
    "rows",
    "to_pose",
]

SMALL = 8
"""Below this many poses, :func:`compose` works on Python floats: numpy's cost per call dominates there."""

Columns = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def columns(rows: np.ndarray) -> Columns:
    """``(N, 7)`` rows as seven column views."""
    return tuple(rows.T)  # type: ignore[return-value]


def rows(cols: Columns) -> np.ndarray:
    """Seven columns as ``(N, 7)`` rows."""
    return np.stack(cols, axis=1)


def _qmul(a: Columns, b: Columns) -> tuple[np.ndarray, ...]:
    aw, ax, ay, az = a[3:]
    bw, bx, by, bz = b[3:]
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def compose(parent: np.ndarray, child: np.ndarray) -> np.ndarray:
    """``parent · child`` on ``(N, 7)`` rows: a pose given in the parent's frame, in the parent's own."""
    if len(parent) < SMALL:
        return np.array(
            [_compose(p, c) for p, c in zip(parent.tolist(), child.tolist(), strict=True)]
        ).reshape(-1, 7)
    return rows(_compose(columns(parent), columns(child)))


def _compose(parent: Columns, child: Columns) -> Columns:
    """The composition on columns, or on one pose's seven floats (the same arithmetic)."""
    w, ux, uy, uz = parent[3:]
    vx, vy, vz = child[:3]
    tx = 2.0 * (uy * vz - uz * vy)
    ty = 2.0 * (uz * vx - ux * vz)
    tz = 2.0 * (ux * vy - uy * vx)
    x = parent[0] + vx + w * tx + (uy * tz - uz * ty)
    y = parent[1] + vy + w * ty + (uz * tx - ux * tz)
    z = parent[2] + vz + w * tz + (ux * ty - uy * tx)
    return (x, y, z, *_qmul(parent, child))  # type: ignore[return-value]


def distance(a: Columns, b: Columns) -> np.ndarray:
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return np.sqrt(dx * dx + dy * dy + dz * dz)


def distances(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row by row: the distance between the positions, and ``|<qa, qb>|``, the cosine of half the
    angle between the orientations (unit quaternions, as the contract says)."""
    d = a[:, :3] - b[:, :3]
    return np.sqrt(np.einsum("ij,ij->i", d, d)), np.abs(np.einsum("ij,ij->i", a[:, 3:], b[:, 3:]))


def angle_between(a: Columns, b: Columns) -> np.ndarray:
    """Rotation angle (rad, in [0, π]) between the orientations, sign-invariant, unnormalised input fine."""
    dot = a[3] * b[3] + a[4] * b[4] + a[5] * b[5] + a[6] * b[6]
    na = a[3] * a[3] + a[4] * a[4] + a[5] * a[5] + a[6] * a[6]
    nb = b[3] * b[3] + b[4] * b[4] + b[5] * b[5] + b[6] * b[6]
    return 2.0 * np.arccos(np.minimum(np.abs(dot) / np.sqrt(na * nb), 1.0))


def offset(observed: Pose, expected: Pose) -> Pose:
    """Observed minus expected: the position difference and the rotation ``q_obs · q_exp⁻¹``."""
    o, e = observed, expected
    conj = (0.0, 0.0, 0.0, e.orientation.w, -e.orientation.x, -e.orientation.y, -e.orientation.z)
    obs = (0.0, 0.0, 0.0, o.orientation.w, o.orientation.x, o.orientation.y, o.orientation.z)
    w, x, y, z = (float(v) for v in _qmul(obs, conj))  # type: ignore[arg-type]
    delta = Vec3(o.position.x - e.position.x, o.position.y - e.position.y, o.position.z - e.position.z)
    return Pose(position=delta, orientation=Quat(w, x, y, z))


def to_pose(cols: Columns, row: int) -> Pose:
    x, y, z, qw, qx, qy, qz = (float(c[row]) for c in cols)
    return Pose(position=Vec3(x, y, z), orientation=Quat(qw, qx, qy, qz))
