"""DVL velocity estimators behind one interface: ``fit(beams, velocity, context)`` and
``predict(beams, context) -> (velocity (M, 3), covariance (M, 3, 3))``, numpy in and out."""

from dvlprob.estimators.base import Estimator
from dvlprob.estimators.beamsnet import BeamsNet
from dvlprob.estimators.ls import LeastSquares
from dvlprob.estimators.mogpr import MOGPR
from dvlprob.estimators.mogpr_sensor import MOGPRSensor

__all__ = ["BeamsNet", "Estimator", "LeastSquares", "MOGPR", "MOGPRSensor", "build_estimator", "training_version"]

#: The estimator class of each ``estimator.name``.
ESTIMATORS: dict[str, type[Estimator]] = {"ls": LeastSquares, "mogpr": MOGPR, "mogpr_sensor": MOGPRSensor,
                                          "beamsnet": BeamsNet}


def training_version(name: str) -> int:
    """The ``training_version`` of the estimator called ``name``, without building it (a config
    that fails to build then fails inside its tracked run); 1 for an unknown name."""
    return ESTIMATORS[name].training_version if name in ESTIMATORS else 1


def build_estimator(cfg, beam_pitch_deg: float, progress: bool = False) -> Estimator:
    """The estimator that ``cfg`` (an ``estimator`` group config) names."""
    if cfg.name == "ls":
        return LeastSquares(beam_pitch_deg, cfg.r_std, cfg.covariance, cfg.beam_noise_std)
    if cfg.name == "mogpr":
        return MOGPR(cfg, progress=progress)
    if cfg.name == "mogpr_sensor":
        return MOGPRSensor(cfg, progress=progress)
    if cfg.name == "beamsnet":
        return BeamsNet(cfg, progress=progress)
    raise ValueError(f"estimator.name: unknown estimator {cfg.name!r} (one of {sorted(ESTIMATORS)})")
