"""The arm's reference motion: dwell at each pose, then move to the next, in a loop (no ROS).

Between two poses the joints follow a quintic (minimum-jerk) blend
s(u) = 10u³ - 15u⁴ + 6u⁵, u = t/T, which starts and ends at rest with zero
acceleration, so the servo's feed-forward (model eq 6) has no steps. After the last
pose the arm moves back to the first. One pose: the arm stands still.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_sim.model import checked_float
from cm_base.arrays import FloatArray


@dataclass(frozen=True)
class Trajectory:
    """Poses visited in turn, each held ``dwell_s`` and reached in ``move_s``.

    Parameters
    ----------
    poses_rad : tuple of tuples of float
        The poses, each n joint angles (rad).
    dwell_s : float
        Time at rest at each pose (s), > 0.
    move_s : float
        Time of each move (s), > 0.
    """

    poses_rad: tuple[tuple[float, ...], ...] = ((0.0, 0.5),)
    dwell_s: float = 10.0
    move_s: float = 2.0

    def __post_init__(self) -> None:
        poses = np.asarray(self.poses_rad, dtype=float)
        if poses.ndim != 2 or poses.shape[0] == 0 or not np.all(np.isfinite(poses)):
            raise ValueError(f'poses_rad must be one or more poses of finite joint angles, '
                             f'got {self.poses_rad!r}')
        object.__setattr__(self, 'poses_rad', tuple(tuple(p) for p in poses.tolist()))
        for name in ('dwell_s', 'move_s'):
            object.__setattr__(self, name, checked_float(name, getattr(self, name)))

    @classmethod
    def from_flat(cls, flat_rad: object, n_joints: int, dwell_s: float,
                  move_s: float) -> Trajectory:
        """A trajectory from the poses one after the other in one list (n_joints each)."""
        v = np.asarray(flat_rad, dtype=float).ravel()
        if v.size == 0 or v.size % n_joints:
            raise ValueError(f'poses_rad needs a multiple of {n_joints} values (one per '
                             f'joint per pose), got {v.size}')
        return cls(tuple(map(tuple, v.reshape(-1, n_joints).tolist())), dwell_s, move_s)

    @property
    def n_joints(self) -> int:
        """Joint angles per pose."""
        return len(self.poses_rad[0])

    @property
    def period_s(self) -> float:
        """Time of one loop through every pose (s)."""
        return len(self.poses_rad) * (self.dwell_s + self.move_s)

    def reference(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Angle (rad), velocity (rad/s) and acceleration (rad/s²) at times ``t_s`` (s).

        Each of shape (len(t_s), n). A single pose gives that pose at rest.
        """
        t = np.asarray(t_s, dtype=float).ravel()
        poses = np.asarray(self.poses_rad)
        n = poses.shape[0]
        if n == 1:
            zero = np.zeros((t.size, poses.shape[1]))
            return np.broadcast_to(poses[0], zero.shape).copy(), zero, zero.copy()
        leg = self.dwell_s + self.move_s
        phase = np.mod(t, self.period_s)
        index = np.minimum((phase // leg).astype(int), n - 1)
        start, end = poses[index], poses[(index + 1) % n]
        u = np.clip((phase - index * leg - self.dwell_s) / self.move_s, 0.0, 1.0)[:, None]
        s = u ** 3 * (10 - 15 * u + 6 * u ** 2)
        ds = 30 * u ** 2 * (1 - u) ** 2 / self.move_s
        dds = 60 * u * (1 - u) * (1 - 2 * u) / self.move_s ** 2
        span = end - start
        return start + s * span, ds * span, dds * span
