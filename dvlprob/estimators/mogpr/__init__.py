"""Multi-output GP regression of the DVL velocity from the beams (paper sections MOGPR and
Proposed Approach): the gpytorch reference model, a fast exact trainer, sparse inference (SGPR,
SVGP) and the prediction caches."""

from dvlprob.estimators.mogpr.estimator import MOGPR

__all__ = ["MOGPR"]
