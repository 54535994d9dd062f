"""BeamsNet (Cohen & Klein 2022): 1-D CNNs from the beams (and IMU) to the DVL velocity.

BeamsNetV2 (DVL only, the variant the paper compares): the current beams and the past 3 beam
samples, Conv1d(4 -> 6, kernel 2) over time + tanh, flatten (18), FC 18 -> 16 ReLU,
16 -> 2 ReLU, concatenated with the current 4 beams, linear 6 -> 3.
BeamsNetV1: 100 IMU samples per ping; one Conv1d(3 -> 6, kernel 2) + ReLU shared by the
accelerometer and the gyro (2 x 6 x 99 = 1188), FC 1188 -> 512 -> 256 -> 64 -> 2 with ReLU and
dropout 0.2, concatenated with the current beams, linear 6 -> 3.

Window sizes come from the context (``dvlprob.data.context``). Inputs and targets are
standardised with the training statistics. The constant R is the
covariance of the validation residuals (the paper set BeamsNet's R by trial and error).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from dvlprob.config.estimator import BeamsNetConfig, build
from dvlprob.dvl import DEFAULT_BEAM_PITCH_DEG, N_BEAMS
from dvlprob.data.context import Context
from dvlprob.estimators.base import Estimator
from dvlprob.estimators.training import History, fit, split

N_OUTPUTS, IMU_AXES = 3, 3


class BeamsNetV2(nn.Module):
    def __init__(self, history: int = 3):
        super().__init__()
        self.conv = nn.Conv1d(N_BEAMS, 6, kernel_size=2)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(6 * history, 16), nn.ReLU(), nn.Linear(16, 2), nn.ReLU())
        self.head = nn.Linear(2 + N_BEAMS, N_OUTPUTS)

    def forward(self, beam_window: torch.Tensor, imu_window: torch.Tensor) -> torch.Tensor:
        """beam_window (B, H + 1, 4), imu_window unused -> (B, 3)."""
        h = torch.tanh(self.conv(beam_window.transpose(1, 2)))
        return self.head(torch.cat([self.fc(h), beam_window[:, -1]], dim=1))


class BeamsNetV1(nn.Module):
    def __init__(self, imu_window: int = 100, dropout: float = 0.2):
        super().__init__()
        self.conv = nn.Conv1d(IMU_AXES, 6, kernel_size=2)  # shared by accelerometer and gyro
        width = 2 * 6 * (imu_window - 1)
        self.fc = nn.Sequential(
            nn.Linear(width, 512), nn.ReLU(), nn.Dropout(dropout), nn.Linear(512, 256), nn.ReLU(), nn.Dropout(dropout),
            nn.Linear(256, 64), nn.ReLU(), nn.Linear(64, 2), nn.ReLU())
        self.head = nn.Linear(2 + N_BEAMS, N_OUTPUTS)

    def forward(self, beam_window: torch.Tensor, imu_window: torch.Tensor) -> torch.Tensor:
        """beam_window (B, H + 1, 4) (only the current ping is used), imu_window (B, W, 6) -> (B, 3)."""
        acc, gyro = imu_window[..., :IMU_AXES].transpose(1, 2), imu_window[..., IMU_AXES:].transpose(1, 2)
        h = torch.cat([torch.relu(self.conv(acc)).flatten(1), torch.relu(self.conv(gyro)).flatten(1)], dim=1)
        return self.head(torch.cat([self.fc(h), beam_window[:, -1]], dim=1))


class BeamsNet(Estimator):
    name, title = "beamsnet", "BeamsNet"

    def __init__(self, beam_pitch_deg: float = DEFAULT_BEAM_PITCH_DEG, beam_unit_vectors: list | None = None,
                 **options: Any):
        """``options``: the keys of ``BeamsNetConfig`` (conf/estimator/beamsnet.yaml; ``trainer``
        as a dict or a ``TrainerConfig``), checked. The network learns the beam geometry itself,
        so ``beam_pitch_deg`` and ``beam_unit_vectors`` are not used."""
        self.cfg = build(BeamsNetConfig, options)
        self.cfg.check()
        self.name = self.cfg.name
        self.history: History | None = None

    @property
    def needs_imu_window(self) -> bool:
        return self.cfg.version == "v1"

    def _network(self, history: int, imu_window: int) -> nn.Module:
        net = BeamsNetV2(history) if self.cfg.version == "v2" else BeamsNetV1(imu_window)
        self.windows = (history, imu_window)
        return net.double()

    def _inputs(self, context: Context | None) -> tuple[torch.Tensor, torch.Tensor]:
        if context is None:
            raise ValueError("BeamsNet needs a context (past beams, IMU windows): see dvlprob.data.context")
        bw = (context.beam_window - self.stats["beam_mean"]) / self.stats["beam_std"]
        iw = (context.imu_window - self.stats["imu_mean"]) / self.stats["imu_std"]
        return torch.as_tensor(bw), torch.as_tensor(iw)

    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "BeamsNet":
        if context is None:
            raise ValueError("BeamsNet needs a context (past beams, IMU windows): see dvlprob.data.context")
        ok = np.isfinite(context.beam_window).all((1, 2)) & np.isfinite(velocity).all(1)
        context, velocity = context[ok], velocity[ok]
        self.stats = {
            "beam_mean": context.beam_window[:, -1].mean(0), "beam_std": context.beam_window[:, -1].std(0),
            "imu_mean": context.imu_window.mean((0, 1)), "imu_std": context.imu_window.std((0, 1)) + 1e-12,
            "y_mean": velocity.mean(0), "y_std": velocity.std(0),
        }
        torch.manual_seed(self.cfg.trainer.seed)
        self.net = self._network(context.beam_window.shape[1] - 1, context.imu_window.shape[1])
        bw, iw = self._inputs(context)
        y = torch.as_tensor((velocity - self.stats["y_mean"]) / self.stats["y_std"])
        mse = nn.MSELoss()
        self.history = fit(self.net, lambda batch: mse(self.net(batch[0], batch[1]), batch[2]), self.cfg.trainer,
                           data=(bw, iw, y), progress=self.progress, desc="beamsnet")
        self.training = self.history.record()
        # constant R from the validation residuals (the same seeded split as the trainer's)
        _, val_idx = split(len(y), self.cfg.trainer.val_fraction, self.cfg.trainer.seed)
        idx = val_idx if len(val_idx) >= 2 * N_OUTPUTS else torch.arange(len(y))
        pred = self._predict(bw[idx], iw[idx])
        self.R = np.cov((pred - velocity[idx.numpy()]).T)
        return self

    def _predict(self, bw: torch.Tensor, iw: torch.Tensor) -> np.ndarray:
        self.net.eval()
        with torch.no_grad():
            return self.net(bw, iw).numpy() * self.stats["y_std"] + self.stats["y_mean"]

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        v = self._predict(*self._inputs(context))
        v[~np.isfinite(context.beam_window).all((1, 2))] = np.nan
        return v, np.broadcast_to(self.R, (len(v), N_OUTPUTS, N_OUTPUTS)).copy()

    def state_dict(self) -> dict[str, Any]:
        return {"version": self.cfg.version, "windows": list(self.windows), "net": self.net.state_dict(),
                "R": torch.as_tensor(self.R),
                **{k: torch.as_tensor(v) for k, v in self.stats.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.cfg.version = state["version"]
        self.net = self._network(*state["windows"])
        self.net.load_state_dict(state["net"])
        self.R = state["R"].numpy()
        self.stats = {k: state[k].numpy() for k in ("beam_mean", "beam_std", "imu_mean", "imu_std", "y_mean", "y_std")}
