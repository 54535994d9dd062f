"""Multi-output GP regression of the DVL velocity from the beams (paper sections MOGPR and
Proposed Approach): the gpytorch reference model, a fast exact trainer and a prediction cache."""

from dvlprob.estimators.mogpr.estimator import MOGPR

__all__ = ["MOGPR"]
