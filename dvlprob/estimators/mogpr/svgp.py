"""SVGP for training sets whose n x m cross-covariances do not fit in memory (Hensman et al. 2013),
from gpytorch's parts: a whitened ``VariationalStrategy`` over m shared inducing points with one
``CholeskyVariationalDistribution`` per output, wrapped in ``IndependentMultitaskVariationalStrategy``
(B = I, eq. (Kronecker)), trained on minibatches by Adam on ``VariationalELBO``.

The kernel, likelihood and linear mean are the ``MOGPRModel``'s own modules, so the trained
hyperparameters are read the same way as for the exact and SGPR models. With whitening,
u_t = L v_t (L L^T = K_mm + jitter I) and q(v_t) = N(mu_t, S_t), the posterior is

    mean_t(x*) = m_t(x*) + k*^T L^-T mu_t
    var_t(x*)  = k** - k*^T L^-T (I - S_t) L^-1 k*

which ``SparsePosterior.svgp`` precomputes in the same form as the SGPR posterior.
"""

from __future__ import annotations

import gpytorch
import torch

from dvlprob.config import TrainerConfig
from dvlprob.estimators.mogpr.model import MOGPRModel
from dvlprob.estimators.training import History, fit


class SVGPModel(gpytorch.models.ApproximateGP):
    """Independent outputs over shared inducing points Z (m, d), with the kernel, likelihood and
    mean of ``exact`` (an ``MOGPRModel``). ``forward(x (n, d))`` is the prior, batch (t, n)."""

    def __init__(self, exact: MOGPRModel, Z: torch.Tensor):
        t = exact.train_targets.shape[-1]
        q = gpytorch.variational.CholeskyVariationalDistribution(len(Z), batch_shape=torch.Size([t]))
        strategy = gpytorch.variational.IndependentMultitaskVariationalStrategy(
            gpytorch.variational.VariationalStrategy(self, Z.clone(), q, learn_inducing_locations=True), num_tasks=t)
        super().__init__(strategy)
        self.mean_module, self.kernel, self.likelihood = exact.mean_module, exact.kernel, exact.likelihood
        self.to(Z.dtype)

    @property
    def base_strategy(self) -> gpytorch.variational.VariationalStrategy:
        return self.variational_strategy.base_variational_strategy

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        t = self.likelihood.num_tasks
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x).T, self.kernel(x).expand(t, len(x), len(x)))


def train_svgp(svgp: SVGPModel, X: torch.Tensor, Y: torch.Tensor, cfg: TrainerConfig, progress: bool = False,
               desc: str = "svgp") -> History:
    """Adam on ``-ELBO / t`` (normalised like ``-mll / (n t)``) over minibatches of
    ``cfg.batch_size`` pings, ``cfg.iterations`` epochs, a tqdm bar per epoch."""
    if cfg.batch_size is None:
        raise ValueError("estimator.trainer.batch_size must be set for SVGP (minibatch) inference")
    elbo = gpytorch.mlls.VariationalELBO(svgp.likelihood, svgp, num_data=len(X))
    t = Y.shape[1]
    return fit(svgp, lambda batch: -elbo(svgp(batch[0]), batch[1]) / t, cfg, data=(X, Y), progress=progress, desc=desc)
