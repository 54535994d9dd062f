"""DVL velocity estimators behind one interface: ``fit(beams, velocity, context)`` and
``predict(beams, context) -> (velocity (M, 3), covariance (M, 3, 3))``, numpy in and out.

Each is a plug-in: its YAML under ``conf/estimator/`` names the class (``_target_``), which the
app builds from the YAML's keys (``dvlprob.run.job.build_estimator``). A user's own estimator is
a subclass of ``Estimator`` anywhere on the path, named the same way."""

from __future__ import annotations

import importlib

from dvlprob.estimators.base import Estimator
from dvlprob.estimators.beamsnet import BeamsNet
from dvlprob.estimators.ls import LeastSquares
from dvlprob.estimators.ls_calibrated import CalibratedLeastSquares
from dvlprob.estimators.mogpr import MOGPR
from dvlprob.estimators.mogpr.sensor import MOGPRSensor

__all__ = ["BeamsNet", "CalibratedLeastSquares", "Estimator", "LeastSquares", "MOGPR", "MOGPRSensor", "estimator_class"]


def estimator_class(target: str) -> type[Estimator]:
    """The class an estimator's ``_target_`` names (``package.module.Class``), imported, without
    building it; a ValueError naming ``estimator._target_`` when there is none."""
    module, _, name = target.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError) as e:
        raise ValueError(f"estimator._target_: cannot import {target!r} ({e})") from e
    if not (isinstance(cls, type) and issubclass(cls, Estimator)):
        raise ValueError(f"estimator._target_: {target!r} is not a subclass of dvlprob.estimators.Estimator")
    return cls
