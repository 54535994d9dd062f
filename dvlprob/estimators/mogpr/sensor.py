"""MOGPRSensor: the multitask GP as a forward model of the DVL's systematic beam error, inverted
per ping, the way a navigation engineer calibrates a sensor.

The paper's MOGPR regresses velocity on the beams, E[v | beams], which shrinks towards the
training velocities. This model keeps the physics of eq. (eqn:7) and learns only what the
geometry does not explain:

    b = T v + mu_r(v) + n,    mu_r ~ GP(A v + c, k),    n ~ N(0, sigma_n^2 I)          (1)

Training pairs are (velocity v, beam residual r = b - T v); the GP is the exact multitask GP
of ``dvlprob.estimators.mogpr.gp`` over the 3 velocity axes with 4 beam outputs, IndexKernel
B = I (eq. (Kronecker)), the summed ARD kernels, and a linear mean whose weights are the
generalised-least-squares estimate under the trained kernel, so a scale factor (A) and a bias
(c) extrapolate beyond the training speeds instead of reverting to a prior.

Prediction solves (1) for v by weighted Gauss-Newton from the LS solution, eq. (eqn:99):

    S = diag(sigma_n^2 + var_r(v_LS)),   J = T + d mu_r / d v,
    v <- v + (J^T S^-1 J)^-1 J^T S^-1 (b - T v - mu_r(v))

over the received (finite) beams only, and returns ``cov = (J^T S^-1 J)^-1``. J and S are
evaluated once, at the LS start, and the gain is held (the chord, or simplified Gauss-Newton,
iteration): the steps (a few cm/s) change d mu_r / d v and var_r, which is far below
sigma_n^2, by a negligible amount, so the iteration converges to the same solution (its rate
is the change of J over a step), and each further pass evaluates only mu_r. A step that would
raise the weighted residual ``r^T S^-1 r`` is not taken and ends that ping's iteration (a
safeguard for a model whose mu_r bends within one step, e.g. trained on a few pings).
``var_r`` is the GP's latent variance of the systematic error (eq. (cov_gpr)), so the
covariance carries the model's own uncertainty besides the beam noise; the uncertainty of the
GLS mean weights (O(sigma_n^2 / n)) is left out. With fewer than 3 beams the velocity is NaN.
Because the solution satisfies the measurement equation rather than a regression onto the
training velocities, it is conditionally unbiased wherever mu_r is right: no shrinkage.

``noise_model=speed``: beam noise whose std grows with the speed (Doppler beam broadening),
``sigma_n^2 (a + c |v|)^2`` in place of sigma_n^2. The profile (a, c) is fitted after training to
the magnitude of the training residuals less mu_r (least squares of |r| on [1, |v|]: for Gaussian
noise E|r| = sqrt(2 / pi) sigma(v)), and normalised to a mean of 1 over the training pings, so the
GP's own sigma_n^2 keeps the level: the first step of a most-likely heteroscedastic GP (Kersting
et al. 2007, ICML). ``constant``: a = 1, c = 0.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import pandas as pd
import torch

from dvlprob.config.estimator import MOGPRSensorConfig, build
from dvlprob.dvl import MIN_BEAMS, beam_matrix, least_squares
from dvlprob.estimators.base import Estimator
from dvlprob.estimators.mogpr import gp, transfer
from dvlprob.estimators.mogpr.cache import Posterior, SharedBasis
from dvlprob.estimators.mogpr.model import LinearMean, MOGPRModel, noise_variances
from dvlprob.estimators.training import History

log = logging.getLogger(__name__)

#: The ``term_selection`` values whose terms and mean weights start from BIC's.
BIC_SELECTIONS = ("bic", "transfer")

#: Standardisation keys saved with a model.
STATS = ("x_mean", "x_std", "y_mean", "y_std", "trained", "kept")
#: The noise profile (a, c) of ``noise_model=constant``, also that of models saved before profiles.
CONSTANT_PROFILE = (1.0, 0.0)


class MOGPRSensor(Estimator):
    """``fit(beams (N, 4), velocity (N, 3))``, ``predict(beams (M, 4)) -> (v (M, 3), cov (M, 3, 3))``.

    Works on plain arrays: ``MOGPRSensor().fit(beams, v)``; ``beam_pitch_deg`` for another DVL."""

    name, title = "mogpr_sensor", "MOGPRSensor"
    prediction_settings = ("cache_rank", "gn_max_iterations", "gn_tolerance")
    #: 1: pings with all four beams; 2: each beam trains on its own pings; 3: BIC term selection;
    #: 4: term selection for SGPR too
    training_version = 4

    def __init__(self, **options: Any):
        """``options``: the keys of ``MOGPRSensorConfig`` (conf/estimator/mogpr_sensor.yaml;
        ``trainer`` as a dict or a ``TrainerConfig``), checked."""
        self.cfg = build(MOGPRSensorConfig, options)
        self.cfg.check()
        self.name = self.cfg.name
        self.T = beam_matrix(self.cfg.beam_pitch_deg, self.cfg.beam_unit_vectors)
        self.history: History | None = None
        self.cache: Posterior | None = None
        self.inference = "exact"  # resolved from cfg.inference by fit
        self.trained = np.ones(self.T.shape[0], dtype=bool)  # the beams the model has learned
        self.kept = np.ones(len(self.cfg.kernels), dtype=bool)  # the kernel terms kept by term selection
        self.noise_profile = np.array(CONSTANT_PROFILE)  # (a, c): beam noise std factor a + c |v|

    def _x(self, velocity: np.ndarray) -> np.ndarray:
        return (velocity - self.x_mean) / self.x_std

    def shared_basis(self) -> SharedBasis | None:
        """``linear_mean=common``: eq. (eqn:7)'s error model as the mean, one scale factor s and
        one bias b for all beams, ``r_i = s b_i^T v + b``; ``mounting``: with the DVL's small
        misalignment phi too (the EKF's misalignment model, ``dvlprob.nav.measurements``),
        ``r_i = s b_i^T v + b_i^T (v x phi) + b``, where ``b_i^T (v x e_j) = (e_j x b_i)^T v``.
        Weights (s, [phi_x, phi_y, phi_z,] b) in each trained beam's standardised units
        (``cache.SharedBasis``; v = x x_std + x_mean, y_i = (r_i - y_mean_i) / y_std_i). None for
        ``per_beam`` (each beam its own A_i, c_i)."""
        if self.cfg.linear_mean == "per_beam":
            return None
        T = self.T[self.trained]
        slopes = [T]  # d r_i / d v per weight, (beams, 3) each
        if self.cfg.linear_mean == "mounting":
            slopes += [np.cross(e, T) for e in np.eye(3)]
        G = np.zeros((len(T), T.shape[1] + 1, len(slopes) + 1))
        for q, a in enumerate(slopes):
            G[:, :-1, q] = a * self.x_std / self.y_std[:, None]
            G[:, -1, q] = a @ self.x_mean / self.y_std
        G[:, -1, -1] = 1.0 / self.y_std
        return SharedBasis(torch.as_tensor(G, dtype=gp.DTYPE), torch.as_tensor(-self.y_mean / self.y_std, dtype=gp.DTYPE))

    def build_model(self, X: torch.Tensor, Y: torch.Tensor, inducing: torch.Tensor | None = None) -> MOGPRModel:
        """The gpytorch model on standardised velocity X (n, 3) and residual Y (n, 4), its
        linear mean started at the ordinary least-squares fit of Y on [X, 1] (of the shared
        weights for ``linear_mean=common``)."""
        H = torch.cat([X, torch.ones(len(X), 1, dtype=gp.DTYPE)], 1)
        ok = torch.isfinite(Y)  # a beam missing from a ping is not observed there
        shared = self.shared_basis()
        if shared is None:
            beta = torch.stack([torch.linalg.lstsq(H[ok[:, j]], Y[ok[:, j], j:j + 1]).solution[:, 0]
                                for j in range(Y.shape[1])])  # (4, d + 1)
        else:
            G, o = shared
            b = torch.linalg.lstsq(torch.cat([(H @ G_t)[ok[:, j]] for j, G_t in enumerate(G)]),
                                   torch.cat([Y[ok[:, j], j] - o[j] for j in range(len(G))])[:, None]).solution[:, 0]
            beta = G @ b
            beta[:, -1] += o
        mean = LinearMean(beta[:, :-1].contiguous(), beta[:, -1].contiguous())
        return gp.build_model(X, Y, mean, self.cfg, "residual", self.inference, inducing)

    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "MOGPRSensor":
        """Train on every ``subsample``-th ping with a finite velocity: exact inference on each
        beam's own pings (a ping that lost a beam still teaches the others), sparse inference on
        the pings with all trained beams. A beam with no return in the training data (a dead
        beam) is left out of the model (its error is unknown, so it is not used at prediction
        either); the others are its outputs."""
        beams = np.asarray(beams, dtype=float)[:: self.cfg.subsample]
        velocity = np.asarray(velocity, dtype=float)[:: self.cfg.subsample]
        T = self.T
        if beams.ndim != 2 or beams.shape[1] != T.shape[0] or velocity.shape != (len(beams), T.shape[1]):
            raise ValueError(f"MOGPRSensor.fit: beams must be (N, {T.shape[0]}) and velocity (N, {T.shape[1]}), "
                             f"got {beams.shape} and {velocity.shape}")
        self.trained = np.isfinite(beams).any(0)
        if not self.trained.all():
            log.warning("mogpr_sensor: beam(s) %s have no return in the training data and are left out",
                        (np.flatnonzero(~self.trained) + 1).tolist())
        received = np.isfinite(beams[:, self.trained]) & np.isfinite(velocity).all(1)[:, None]
        some, complete = received.any(1), received.all(1)
        self.inference = gp.inference_for(self.cfg, int(some.sum()))
        ok = some if self.inference == "exact" else complete  # the sparse bounds take complete pings
        if ok.sum() < 2:
            raise ValueError("MOGPRSensor.fit: fewer than 2 pings with a finite velocity and the trained beams")
        velocity, residual = velocity[ok], (beams[ok] - velocity[ok] @ T.T)[:, self.trained]  # NaN: not received
        self.x_mean, self.x_std = velocity.mean(0), unit_if_zero(velocity.std(0))
        self.y_mean, self.y_std = np.nanmean(residual, 0), unit_if_zero(np.nanstd(residual, 0))
        X = torch.as_tensor(self._x(velocity), dtype=gp.DTYPE)
        Y = torch.as_tensor((residual - self.y_mean) / self.y_std, dtype=gp.DTYPE)
        log.info("mogpr_sensor: n = %d training pings (%d of them without every trained beam) -> %s inference "
                 "(estimator.inference=%s)", len(X), int((ok & ~complete).sum()), self.inference, self.cfg.inference)
        self.model = self.build_model(X, Y)
        self.history = gp.train(self.model, self.cfg, self.inference, progress=self.progress, desc="mogpr_sensor",
                                warm=self.warm)
        self.training = self.history.record()
        groups = None if context is None else np.asarray(context.trajectory)[:: self.cfg.subsample][ok]
        self.kept = self.select_terms(groups)
        self.cache = self.posterior()
        self.noise_profile = self.fit_noise_profile(velocity, residual)
        self.noise_profile = self.noise_profile * self.error_velocity_scale(velocity, residual)
        return self

    def fit_noise_profile(self, velocity: np.ndarray, residual: np.ndarray) -> np.ndarray:
        """(a, c) of ``noise_model=speed`` from the training velocities (n, 3) and residuals (n, k)
        (NaN: not received) less mu_r: least squares of |r| on [1, |v|] over the received beams,
        scaled to a mean of 1 of (a + c |v|)^2 over the pings; c >= 0. CONSTANT_PROFILE for
        ``constant``."""
        if self.cfg.noise_model == "constant":
            return np.array(CONSTANT_PROFILE)
        r = np.abs(residual - self.systematic_mean(velocity)[:, self.trained])
        speed = np.broadcast_to(np.linalg.norm(velocity, axis=1)[:, None], r.shape)
        ok = np.isfinite(r)
        (a, c), *_ = np.linalg.lstsq(np.column_stack([np.ones(ok.sum()), speed[ok]]), r[ok], rcond=None)
        if c < 0:  # noise that falls with the speed is not this model: a constant level
            a, c = 1.0, 0.0
        factor = a + c * np.linalg.norm(velocity, axis=1)
        profile = np.array([a, c]) / np.sqrt(np.mean(factor**2))
        log.info("mogpr_sensor: beam noise std factor %.3f + %.3f |v| (noise_model=speed)", *profile)
        return profile

    def error_velocity_scale(self, velocity: np.ndarray, residual: np.ndarray) -> float:
        """``noise_level=error_velocity``: the factor on the beam noise std that makes its mean
        variance over the training pings the error velocity's (1.0 for ``likelihood``).

        A Janus DVL's four beams measure three velocity components; what is left, the error
        velocity e = n^T b with n the unit left null vector of T (n^T T = 0), holds the beams'
        own noise and none of the velocity (Teledyne RD Instruments 2010, "ADCP coordinate
        transformation", the error velocity): for independent beam noise E e^2 = sigma^2. The
        training residual's noise (sigma_n) also holds the label's error, T times the label's
        velocity error, which lies in T's columns and so not in e. Here e = n^T (r - mu_r(v)) over
        the training pings (n, 3), residuals (n, k) with every beam."""
        if self.cfg.noise_level == "likelihood":
            return 1.0
        if self.trained.sum() != self.T.shape[0]:
            raise ValueError("estimator.noise_level=error_velocity needs all four beams in the training data")
        n = np.linalg.svd(self.T)[0][:, -1]  # the left null vector
        r = residual - self.systematic_mean(velocity)
        full = np.isfinite(r).all(1)
        level = np.mean((r[full] @ n) ** 2)
        model = np.mean(self.noise_variance()) * np.mean(self.noise_factor(velocity[full]))
        log.info("mogpr_sensor: beam noise std %.4f m/s from the error velocity, %.4f from the likelihood "
                 "(estimator.noise_level=error_velocity)", np.sqrt(level), np.sqrt(model))
        return float(np.sqrt(level / model))

    def noise_factor(self, velocity: np.ndarray) -> np.ndarray:
        """(a + c |v|)^2 at velocities (M, 3), the factor on sigma_n^2, ``(M,)``."""
        return (self.noise_profile[0] + self.noise_profile[1] * np.linalg.norm(velocity, axis=1)) ** 2

    def select_terms(self, groups: np.ndarray | None = None) -> np.ndarray:
        """The kernel terms to keep (``estimator.term_selection``; BIC needs the exact NLL or
        SGPR's collapsed bound, so an SVGP model keeps all; ``transfer`` then tests BIC's terms
        on held-out trajectories, ``groups`` (n,) the training pings' trajectories, with exact
        inference and two trajectories or more), logged."""
        kept = np.ones(len(self.cfg.kernels), dtype=bool)
        if self.cfg.term_selection in BIC_SELECTIONS and self.inference in gp.SELECTABLE:
            kept = np.array(gp.select_terms(self.model, list(self.cfg.kernels), self.inference))
        if self.cfg.term_selection == "transfer":
            if self.inference != "exact" or groups is None or len(np.unique(groups)) < 2:
                log.warning("mogpr_sensor: term_selection=transfer needs exact inference and two training trajectories "
                            "or more; BIC's terms are kept")
            else:
                kept = np.array(self.transferable(kept, groups))
        log.info("mogpr_sensor: kernel terms kept %s of %s", [k for k, keep in zip(self.cfg.kernels, kept) if keep],
                 list(self.cfg.kernels))
        return kept

    def transferable(self, kept: np.ndarray, groups: np.ndarray) -> list[bool]:
        """BIC's ``kept`` terms less those that do not lower the held-out trajectories' slow
        horizontal velocity error (``transfer.select_transferable``)."""
        X, Y = self.model.train_inputs[0], self.model.train_targets
        with torch.no_grad():
            noise = np.broadcast_to(noise_variances(self.model.likelihood).numpy().reshape(-1), (Y.shape[1],))
        P = np.linalg.pinv(self.T[self.trained])[:2]  # the horizontal rows of the beams' LS inverse
        window = max(1, round(transfer.LOWFREQ_PINGS / self.cfg.subsample))
        return transfer.select_transferable(X, Y, noise, gp.kernel_spec(self.model, list(self.cfg.kernels)),
                                            kept.tolist(), groups, self.y_std, P, window)

    def posterior(self) -> Posterior:
        """The prediction cache: the kept kernel terms, the GLS linear mean (shared or per beam;
        with ``term_selection=bic``, eq. (eqn:7)'s common scale factor and bias only where the
        data support them)."""
        return gp.posterior(self.model, self.cfg, self.inference, basis_mean=True, shared=self.shared_basis(),
                            kept=self.kept.tolist(), select_mean=self.cfg.term_selection in BIC_SELECTIONS)

    def _all_beams(self, trained: np.ndarray, fill: float = np.nan) -> np.ndarray:
        """Columns of the trained beams (M, k, ...) placed among all beams (M, 4, ...); ``fill``
        for the beams the model left out."""
        out = np.full((len(trained), len(self.trained), *trained.shape[2:]), fill)
        out[:, self.trained] = trained
        return out

    def systematic_error(self, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The learned beam error at velocities (M, 3): mean mu_r (M, 4), latent variance
        var_r (M, 4) [(m/s)^2] (NaN for a beam left out of training) and Jacobian
        d mu_r / d v (M, 4, 3) (0 for it)."""
        if self.cache is None:
            raise RuntimeError("MOGPRSensor used before fit or load")
        mean, var, jac = self.cache.predict_with_jacobian(self._x(velocity))
        return (self._all_beams(mean * self.y_std + self.y_mean), self._all_beams(var * self.y_std**2),
                self._all_beams(jac * (self.y_std[:, None] / self.x_std[None, :]), 0.0))

    def systematic_mean(self, velocity: np.ndarray) -> np.ndarray:
        """mu_r at velocities (M, 3), ``(M, 4)`` [m/s]: the mean alone, one pass over the cache."""
        if self.cache is None:
            raise RuntimeError("MOGPRSensor used before fit or load")
        return self._all_beams(self.cache.mean(self._x(velocity)) * self.y_std + self.y_mean)

    def noise_variance(self) -> np.ndarray:
        """sigma_n^2 per beam, (4,) [(m/s)^2] (NaN for a beam left out of training)."""
        return self._all_beams((self.cache.noise * self.y_std**2)[None])[0]

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Newton solution of eq. (1) per ping and its covariance (see the module docstring)."""
        beams = np.asarray(beams, dtype=float)
        T = self.T
        if beams.ndim != 2 or beams.shape[1] != T.shape[0]:
            raise ValueError(f"beams must have shape (M, {T.shape[0]}), got {beams.shape}")
        valid = np.isfinite(beams) & self.trained
        if (np.isfinite(beams) & ~self.trained).any():
            log.warning("mogpr_sensor: beam(s) %s were not in the training data; their returns are not used",
                        (np.flatnonzero(~self.trained) + 1).tolist())
        v = least_squares(np.where(valid, beams, np.nan), T).velocity
        cov = np.full((len(beams), 3, 3), np.nan)
        active = np.flatnonzero(valid.sum(1) >= MIN_BEAMS)
        if active.size == 0:
            return v, cov
        b = np.where(valid, beams, 0.0)
        mu, var, dmu = self.systematic_error(v[active])
        noise = self.noise_variance() * self.noise_factor(v[active])[:, None]
        W = np.where(valid[active], 1.0 / (noise + var), 0.0)  # S^-1 on received beams, 0 elsewhere
        J = T[None] + dmu  # (m, 4, 3)
        JtW = np.swapaxes(J, 1, 2) * W[:, None, :]
        cov[active] = np.linalg.inv(JtW @ J)  # (J^T S^-1 J)^-1
        gain = cov[active] @ JtW  # (m, 3, 4), held for the chord iteration

        def residual(rows: np.ndarray, v_rows: np.ndarray, mu_rows: np.ndarray) -> np.ndarray:
            return np.where(valid[rows], b[rows] - v_rows @ T.T - mu_rows, 0.0)

        r = residual(active, v[active], mu)
        for _ in range(self.cfg.gn_max_iterations):
            step = np.einsum("mij,mj->mi", gain, r)
            trial = v[active] + step
            mu = self.systematic_mean(trial)
            r_trial = residual(active, trial, mu)
            # a step that raises the weighted residual is not taken (the held gain is off there)
            better = (W * r_trial**2).sum(1) <= (W * r**2).sum(1)
            v[active[better]] = trial[better]
            moving = better & (np.abs(step).max(1) > self.cfg.gn_tolerance)
            active, gain, W, mu, r = active[moving], gain[moving], W[moving], mu[moving], r_trial[moving]
            if active.size == 0:
                break
        return v, cov

    def predict_beams(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Beam-level output for the tightly coupled update: the beams less the learned systematic
        error, ``b - mu_r(v_hat)``, with variance ``sigma_n^2 + var_r(v_hat)``. v_hat is this model's
        velocity; a ping with fewer than 3 beams has none, so it takes the last one of its
        trajectory (``context.trajectory``; mu_r changes slowly with v), or the training mean
        velocity before the first (``beams_at``). ``(M, 4) -> (M, 4), (M, 4)``."""
        beams = np.asarray(beams, dtype=float)
        v, _ = self.predict(beams)
        groups = context.trajectory if context is not None else np.zeros(len(beams))
        return self.beams_at(beams, pd.DataFrame(v).groupby(groups).ffill().to_numpy())

    def beams_at(self, beams: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``predict_beams`` at the velocities v (M, 3) (NaN: the training mean velocity), one ping
        at a time as the navigator makes them (``dvlprob.run.pings``). ``(M, 4) -> (M, 4), (M, 4)``."""
        held = np.where(np.isfinite(v), v, self.x_mean)
        mu, var, _ = self.systematic_error(held)
        return beams - mu, self.noise_variance() * self.noise_factor(held)[:, None] + var

    def describe(self) -> dict[str, Any]:
        return {**gp.describe(self.model, self.inference),
                "kernels_kept": [k for k, keep in zip(self.cfg.kernels, self.kept) if keep]}

    def can_warm_start(self) -> bool:
        return gp.converges(self.cfg)

    def state_dict(self) -> dict[str, Any]:
        return {**gp.model_state(self.model, self.cfg, self.prediction_settings, self.inference, self.training),
                **{k: torch.as_tensor(getattr(self, k)) for k in STATS},
                "noise_profile": torch.as_tensor(self.noise_profile)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        gp.restore_config(self.cfg, state)
        self.training = state.get("training")
        self.inference = state["inference"]
        self.T = beam_matrix(self.cfg.beam_pitch_deg, self.cfg.beam_unit_vectors)
        for k in STATS:
            setattr(self, k, state[k].numpy())
        self.noise_profile = state["noise_profile"].numpy() if "noise_profile" in state else np.array(CONSTANT_PROFILE)
        self.model = self.build_model(state["X"], state["Y"], gp.saved_inducing(state))
        self.model.load_state_dict(state["model"])  # includes the GLS mean weights
        self.cache = self.posterior()  # the same GLS weights again


def unit_if_zero(std: np.ndarray) -> np.ndarray:
    """A standardisation scale: 1 where the data are constant (an exactly known error)."""
    return np.where(std > 0, std, 1.0)
