"""The trajectory a planner returns: MINCO pieces anchored at a trial time."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dodgelab.planning.minco import eval_pieces


@dataclass(frozen=True)
class Trajectory:
    """Piecewise quintic starting at trial time ``t0`` (s).

    ``T`` (M,) are the piece durations and ``coeffs`` (M, 6, 3) the coefficients in
    ascending powers of each piece's local time. Beyond either end the trajectory
    holds its end state (time is clamped).
    """

    t0: float
    T: np.ndarray
    coeffs: np.ndarray

    @property
    def duration(self) -> float:
        """Total duration ΣT (s)."""
        return float(np.sum(self.T))

    @property
    def t_end(self) -> float:
        """Trial time of the end state."""
        return self.t0 + self.duration

    def evaluate(self, t_abs: np.ndarray | float, order: int = 0) -> np.ndarray:
        """Derivative ``order`` (0 position, 1 velocity, 2 acceleration, ...) at trial times
        ``t_abs``, clamped to [t0, t_end]; shape ``np.shape(t_abs) + (3,)``."""
        return eval_pieces(self.coeffs, self.T, np.asarray(t_abs, dtype=float) - self.t0, order)

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Times every ``dt`` from t0 to t_end (end included) and position, velocity,
        acceleration there: ``(t (n,), p (n, 3), v (n, 3), a (n, 3))``."""
        n = max(2, int(np.ceil(self.duration / dt)) + 1)
        t = np.linspace(self.t0, self.t_end, n)
        return t, self.evaluate(t, 0), self.evaluate(t, 1), self.evaluate(t, 2)
