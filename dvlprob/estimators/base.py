"""The estimator interface."""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np
import torch


class Estimator(ABC):
    """Maps beam velocities (N, 4) to a DVL-frame velocity (N, 3) and its covariance (N, 3, 3).

    ``context`` carries what the data layer builds for models that need more than the current
    ping (past beam windows, IMU windows), in time order per trajectory; models that use only
    the current ping ignore it.

    The app builds an estimator from its YAML (``conf/estimator/<option>.yaml``): the class that
    ``_target_`` names, called with the YAML's other keys (``name`` among them) and
    ``beam_pitch_deg``. A user's own estimator is a subclass in their own package whose
    constructor takes those keys, with its YAML in their own conf folder
    (``hydra.searchpath=[file://DIR]``): ``python -m dvlprob estimator=<option>`` runs it.
    """

    #: The estimator's family (the YAML's ``name``): model files, runs and reports are named by it.
    name: str
    #: What reports call it (default: ``name``), and whether it is a classical baseline, listed
    #: before the learned models.
    title: str = ""
    baseline: bool = False
    #: Whether training shows progress bars (the app sets it from ``progress``).
    progress: bool = False
    #: Config fields that change only ``predict``, not the trained state (kept out of model keys).
    prediction_settings: tuple[str, ...] = ()
    #: Part of the model cache key: raised when ``fit`` trains differently for the same config,
    #: so that a model cached by an older ``fit`` is trained again instead of reused.
    training_version: int = 1
    #: The beam matrix that ``predict_beams``' corrected beams follow, against the configured DVL
    #: frame; None: the configured Janus matrix (every model but the oracle, which knows the
    #: DVL's true mounting).
    beam_matrix: np.ndarray | None = None
    #: Whether ``predict`` reads the IMU samples before each ping (``Context.imu_window``), which
    #: the navigator's per-ping model does not give (``dvlprob.run.pings``).
    needs_imu_window: bool = False
    #: What the fit that made the trained model did (``dvlprob.estimators.training.History.record``),
    #: saved with it: metrics.json's ``training``; None for a model without a training loop.
    training: dict[str, Any] | None = None
    #: A trained model's saved state and its file name that the next ``fit`` starts from
    #: (``store.cached_model``, when ``can_warm_start``); None: the documented init.
    warm: tuple[dict[str, Any], str] | None = None

    def can_warm_start(self) -> bool:
        """Whether ``fit`` from another model's state ends where it ends from its own init (a fit
        to convergence), so that a warm start changes its time, not its result."""
        return False

    @abstractmethod
    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "Estimator":
        """Train on pairs (beams (N, 4), velocity (N, 3)); returns self."""

    @abstractmethod
    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Velocity (M, 3) and covariance (M, 3, 3) for beams (M, 4)."""

    @abstractmethod
    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything needed to predict, as tensors (loadable with ``weights_only=True``)."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None: ...

    def describe(self) -> dict[str, Any]:
        """What the trained model is, beyond its config (for metrics.json and MLflow tags)."""
        return {}

    def save(self, path: Path | str) -> None:
        torch.save(self.state_dict(), path)

    def load(self, path: Path | str) -> "Estimator":
        self.load_state_dict(torch.load(path, weights_only=True))
        return self
