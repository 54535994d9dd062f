"""What models that look beyond the current ping need, built per trajectory in time order."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dvlprob.data.trajectory import Trajectory
from dvlprob.random_streams import mission_id

#: BeamsNetV2 sees the current ping and the 3 before it; BeamsNetV1 the 100 IMU samples (1 s)
#: up to the ping (Cohen & Klein's BeamsNet papers).
BEAM_HISTORY = 3
IMU_WINDOW = 100


@dataclass(frozen=True)
class Context:
    """``beam_window`` (N, H + 1, 4): the H previous pings' beams and the current one, oldest
    first (the first pings repeat ping 0); ``imu_window`` (N, W, 6): accelerometer and gyro
    samples up to each ping (repeating the first sample before the IMU starts); ``trajectory``
    (N,): the mission of each ping, ``random_streams.mission_id`` of its key (a trajectory's
    number), for splits and error statistics by trajectory."""

    beam_window: np.ndarray
    imu_window: np.ndarray
    trajectory: np.ndarray

    def __getitem__(self, idx) -> "Context":
        return Context(self.beam_window[idx], self.imu_window[idx], self.trajectory[idx])

    @staticmethod
    def concat(parts: list["Context"]) -> "Context":
        return Context(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("beam_window", "imu_window", "trajectory")))


def build_context(traj: Trajectory, beams: np.ndarray, history: int = BEAM_HISTORY, imu_window: int = IMU_WINDOW) -> Context:
    """Context for the pings of one trajectory, whose beams (N, 4) are in time order."""
    n = len(beams)
    lags = np.arange(-history, 1)
    beam_idx = np.clip(np.arange(n)[:, None] + lags[None, :], 0, n - 1)
    imu = np.concatenate([traj.imu.acc, traj.imu.gyro], axis=1)
    end = np.searchsorted(traj.imu.t, traj.dvl.t, side="right")  # samples with t <= ping time
    imu_idx = np.clip(end[:, None] + np.arange(-imu_window, 0)[None, :], 0, len(imu) - 1)
    return Context(beam_window=beams[beam_idx], imu_window=imu[imu_idx], trajectory=np.full(n, mission_id(traj.key)))
