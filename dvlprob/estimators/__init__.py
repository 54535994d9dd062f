"""DVL velocity estimators behind one interface: ``fit(beams, velocity)`` and
``predict(beams) -> (velocity (M, 3), covariance (M, 3, 3))``, numpy in and out."""

from dvlprob.estimators.base import Estimator
from dvlprob.estimators.ls import LeastSquares

__all__ = ["Estimator", "LeastSquares", "build_estimator"]


def build_estimator(cfg, beam_pitch_deg: float) -> Estimator:
    """The estimator that ``cfg`` (an ``estimator`` group config) names."""
    if cfg.name == "ls":
        return LeastSquares(beam_pitch_deg, cfg.r_std, cfg.covariance, cfg.beam_noise_std)
    raise ValueError(f"estimator.name: unknown estimator {cfg.name!r}")
