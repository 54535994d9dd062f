"""The ``error_model`` group: how the filter treats the estimator's errors in time
(``dvlprob.estimators.gauss_markov``), and its check."""

from __future__ import annotations

from dataclasses import dataclass

from dvlprob.config.rules import one_of

#: ``error_model.name``.
ERROR_MODELS = ("white", "gauss_markov")


@dataclass
class ErrorModelConfig:
    """How the filter treats the estimator's errors in time (``dvlprob.estimators.gauss_markov``):
    ``white`` (R_k as the estimator gives it) or ``gauss_markov`` (R_k inflated by the
    effective-sample factor of a first-order Gauss-Markov error identified by ``folds``-fold
    cross-validation over the training trajectories)."""

    #: ``white`` or ``gauss_markov``.
    name: str = "white"
    #: Groups of training trajectories for the cross-validated identification.
    folds: int = 3


def check(error_model: ErrorModelConfig, train: list[int]) -> None:
    """The model's name, and for ``gauss_markov`` folds among the training trajectories ``train``
    (``data.train``): at least 2 and at most one per trajectory."""
    one_of("error_model.name", error_model.name, ERROR_MODELS)
    if error_model.name == "gauss_markov" and not 2 <= error_model.folds <= len(train):
        raise ValueError(f"error_model.folds must be in [2, {len(train)}] (the training trajectories of data.train), "
                         f"got {error_model.folds}")
