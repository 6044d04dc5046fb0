"""Discrete Dynamic Movement Primitives (Ijspeert et al. 2013): one controller per segmented action.

Per dimension, a critically damped spring towards the goal g is shaped by a
forcing term f that fades with a canonical phase x:

    tau x'  = -alpha_x x
    tau z'  = alpha_z (beta_z (g - y) - z) + f(x),   tau y' = z
    f(x)    = x (g - y0) / (g_d - y0_d) * sum_i psi_i(x) w_i / sum_i psi_i(x)

with Gaussian basis functions psi_i placed evenly in time. The weights are
fitted by locally weighted regression to the forcing term the demonstrations
needed, each demonstration in its own duration and amplitude, so several
demonstrations average into one shape (least squares on the scaled forcing
term, so a demonstration counts in a dimension as much as it moves there). A
rollout from a new start to a new goal scales the shape by the new amplitude (a
dimension whose demonstrated amplitude is nearly zero is not scaled, which would
amplify noise) and reaches the goal because f vanishes with x.

We wrote this instead of using ``movement-primitives``: its sdist builds a
Cython extension (needs Cython and a C compiler at install) and imports
``pytransform3d`` and ``scipy`` without declaring them; a discrete DMP is a
page of numpy. The DMP is dimension-agnostic: the caller chooses the space
(joint space is what the executor runs directly; see the README).
"""

from __future__ import annotations

from typing import NamedTuple

import msgspec
import numpy as np

from services.detector.errors import DatasetError

__all__ = ["Dmp", "DmpParameters", "Rollout"]

PHASE_END = 0.01
"""The canonical phase at the end of the demonstrated duration: the forcing term is 1 % of its start."""


class DmpParameters(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A learned DMP as data (to store beside a plan or a checkpoint): weights (n_dims x n_basis)."""

    weights: list[list[float]]
    amplitude: list[float]
    duration: float
    alpha_z: float = 25.0
    beta_z: float = 6.25


class Rollout(NamedTuple):
    """An executable trajectory: times (T,) from 0 in s, positions (T, D), velocities (T, D)."""

    t: np.ndarray
    y: np.ndarray
    yd: np.ndarray


def _demo(demo: np.ndarray, index: int) -> np.ndarray:
    d = np.asarray(demo, dtype=np.float64)
    if d.ndim != 2 or len(d) < 3:
        raise DatasetError(f"demonstration {index} must have shape (T, D) with T >= 3; got {np.shape(demo)}")
    if not np.isfinite(d).all():
        raise DatasetError(f"demonstration {index} holds non-finite values")
    return d


class Dmp:
    """A discrete DMP over D dimensions, learned with :meth:`fit`, run with :meth:`rollout`."""

    def __init__(self, params: DmpParameters) -> None:
        self.params = params
        self.weights = np.asarray(params.weights, dtype=np.float64)
        self.amplitude = np.asarray(params.amplitude, dtype=np.float64)
        n_basis = self.weights.shape[1]
        self.alpha_x = -np.log(PHASE_END)
        self.centres = np.exp(-self.alpha_x * np.linspace(0.0, 1.0, n_basis))
        spacing = np.diff(self.centres, append=self.centres[-1] * self.centres[-1] / self.centres[-2])
        self.widths = 1.0 / (spacing**2)

    @classmethod
    def fit(cls, demos: list[np.ndarray], dt: float, *, n_basis: int = 30, alpha_z: float = 25.0) -> Dmp:
        """Learn from demonstrations (T_k, D) sampled every ``dt`` s; durations may differ, D may not."""
        if not demos:
            raise DatasetError("a DMP needs at least one demonstration")
        if dt <= 0 or n_basis < 2:
            raise DatasetError(f"dt must be > 0 and n_basis >= 2; got dt {dt}, n_basis {n_basis}")
        arrays = [_demo(d, i) for i, d in enumerate(demos)]
        dims = {a.shape[1] for a in arrays}
        if len(dims) > 1:
            raise DatasetError(f"demonstrations have different dimensions: {sorted(dims)}")
        amplitude = np.mean([a[-1] - a[0] for a in arrays], axis=0)
        duration = float(np.mean([(len(a) - 1) * dt for a in arrays]))
        base = cls(
            DmpParameters(
                weights=np.zeros((dims.pop(), n_basis)).tolist(),
                amplitude=amplitude.tolist(),
                duration=duration,
                alpha_z=alpha_z,
                beta_z=alpha_z / 4.0,
            )
        )
        return cls(msgspec.structs.replace(base.params, weights=base._regress(arrays, dt).tolist()))

    def _scale(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """How much the forcing term is stretched per dimension for a movement from start to goal."""
        reference = np.abs(self.amplitude).max(initial=0.0)
        flat = np.abs(self.amplitude) <= 1e-3 * max(reference, 1e-9)
        return np.where(flat, 1.0, (goal - start) / np.where(flat, 1.0, self.amplitude))

    def _psi(self, x: np.ndarray) -> np.ndarray:
        """Gaussian basis activations, (len(x), n_basis)."""
        return np.exp(-self.widths * (x[:, None] - self.centres) ** 2)

    def _forcing(self, x: float) -> np.ndarray:
        """The learned forcing term at phase x before amplitude scaling, (D,)."""
        psi = self._psi(np.array([x]))[0]
        return x * (self.weights @ psi) / max(psi.sum(), 1e-300)

    def _regress(self, demos: list[np.ndarray], dt: float) -> np.ndarray:
        """Locally weighted regression of f = x s w: w_i = sum psi_i x s f / sum psi_i (x s)^2, per dimension.

        ``s`` is each demonstration's own :meth:`_scale`, the factor a rollout of
        its start and goal applies. Dividing each forcing term by it instead would
        multiply a demonstration that barely moves net in a dimension (a 2 cm
        excursion ending 0.5 mm from its start, beside one that moves 10 cm) by
        its tiny scale's inverse, and that shape would then throw the other
        demonstration's rollout metres off; weighted by s^2, it counts little in
        that dimension's shape instead.
        """
        p = self.params
        phases, targets, scales = [], [], []
        for d in demos:
            tau = (len(d) - 1) * dt
            yd = np.gradient(d, dt, axis=0)
            ydd = np.gradient(yd, dt, axis=0)
            goal, start = d[-1], d[0]
            force = tau**2 * ydd - p.alpha_z * (p.beta_z * (goal - d) - tau * yd)
            phases.append(np.exp(-self.alpha_x * np.arange(len(d)) * dt / tau))
            targets.append(force)
            scales.append(np.broadcast_to(self._scale(start, goal), force.shape))
        x, f, s = np.concatenate(phases), np.concatenate(targets), np.concatenate(scales)
        psi = self._psi(x)
        xs = x[:, None] * s
        return (psi.T @ (xs * f) / np.maximum(psi.T @ xs**2, 1e-300)).T

    def rollout(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        *,
        duration: float | None = None,
        dt: float = 0.01,
        start_velocity: np.ndarray | None = None,
    ) -> Rollout:
        """The movement from ``start`` to ``goal`` (D,) over ``duration`` s (the demonstrations' mean).

        ``start_velocity`` (D,) continues a movement already under way (an action
        segmented out of a longer demonstration starts moving); at rest by default.
        Integrated with Euler steps of at most 1 ms; returned every ``dt`` s, the
        last sample at the duration.
        """
        p = self.params
        start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        dims = self.weights.shape[0]
        if start.shape != (dims,) or goal.shape != (dims,):
            raise DatasetError(
                f"start and goal must have shape ({dims},); got {start.shape} and {goal.shape}"
            )
        tau = p.duration if duration is None else duration
        if tau <= 0 or dt <= 0:
            raise DatasetError(f"duration and dt must be > 0; got duration {tau}, dt {dt}")
        samples = max(round(tau / dt), 1)
        sub = max(int(np.ceil(dt / 1e-3)), 1)
        h = tau / samples / sub
        scale = self._scale(start, goal)
        v0 = np.zeros(dims) if start_velocity is None else np.asarray(start_velocity, dtype=np.float64)
        if v0.shape != (dims,):
            raise DatasetError(f"start_velocity must have shape ({dims},); got {v0.shape}")
        y, z = start.copy(), v0 * tau
        ys, yds = [y.copy()], [z / tau]
        for k in range(samples * sub):
            x = np.exp(-self.alpha_x * k * h / tau)
            force = self._forcing(x) * scale
            z = z + h / tau * (p.alpha_z * (p.beta_z * (goal - y) - z) + force)
            y = y + h / tau * z
            if (k + 1) % sub == 0:
                ys.append(y.copy())
                yds.append(z / tau)
        return Rollout(np.linspace(0.0, tau, samples + 1), np.array(ys), np.array(yds))
