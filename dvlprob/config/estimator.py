"""The ``estimator`` group: the built-in estimators' schemas, their allowed values and checks.

An estimator's YAML (``conf/estimator/<option>.yaml``) names its class with ``_target_`` and its
family with ``name``; the app builds the class from the YAML's keys plus ``beam_pitch_deg``
(``dvlprob.run.job.build_estimator``, Hydra's ``instantiate``). A built-in's keys are checked here,
before any data is loaded: its schema (a subclass of ``EstimatorConfig``, found by its
``_target_``) is built from them and checks itself, and the estimator's constructor does the same
for a user who builds it in Python. A user's own estimator needs no schema (its constructor
checks its keys). Adding a built-in is its module, its schema here and its YAML.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, List, Optional

from omegaconf import MISSING

from dvlprob.config.rules import at_least, check_beam_pitch, one_of
from dvlprob.dvl import DEFAULT_BEAM_PITCH_DEG

#: Teledyne RDI Workhorse Navigator velocity noise std [m/s], the manufacturer figure the paper
#: uses for LS's constant R (Fig. mes_cov).
DVL_MANUFACTURER_STD = 0.02
#: The summed kernel terms of the GPs (``estimator.kernels``), each a ScaleKernel with ARD.
GP_KERNELS = ("rbf", "matern32", "rq")
#: ``estimator.noise``, ``estimator.inference``, ``estimator.engine``.
GP_NOISE = ("shared", "per_task")
INFERENCE = ("auto", "exact", "sparse", "sgpr", "svgp")
ENGINES = ("fast", "gpytorch")
#: ``estimator.term_selection``: keep every kernel term, or drop the terms the data do not support
#: by the Bayesian information criterion (``dvlprob.estimators.mogpr.gp.select_terms``).
TERM_SELECTION = ("none", "bic", "transfer")
#: MOGPR's ``mean`` and ``covariance``.
MOGPR_MEANS = ("zero", "ls")
MOGPR_COVARIANCES = ("latent", "predictive")
#: MOGPRSensor's ``linear_mean``: eq. (eqn:7)'s scale factor and bias common to the beams, the
#: same with the DVL's misalignment, or each beam's own; its ``noise_model``.
LINEAR_MEANS = ("common", "mounting", "per_beam")
NOISE_MODELS = ("constant", "speed")
#: MOGPRSensor's ``noise_level``: the beam noise of its R from the GP's likelihood or the error velocity.
NOISE_LEVELS = ("likelihood", "error_velocity")
#: ``estimator.correction`` of the calibrated LS: the models of ``dvlprob.calibration.correction``.
CORRECTIONS = ("mounting", "linear")
#: BeamsNet's ``version``.
BEAMSNET_VERSIONS = ("v1", "v2")
#: The training loop's optimisers (``estimator.trainer.optimizer``, ``dvlprob.estimators.training``).
OPTIMIZERS = ("adam", "lbfgs")


@dataclass
class EstimatorConfig:
    """What every estimator's YAML has: the class it builds (``_target_``) and the estimator's
    family name (``name``: reports, model file names and run names use it)."""

    #: The estimator's class, ``package.module.Class`` (a subclass of
    #: ``dvlprob.estimators.Estimator``), built from the other keys and ``dvl.beam_pitch_deg``.
    _target_: str = MISSING
    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = MISSING

    def check(self) -> None:
        """Each key of this estimator against its allowed values (a ValueError naming it)."""


class LSCovariance(str, Enum):
    constant = "constant"  # r_std^2 I, the paper's choice for LS (Fig. mes_cov)
    propagated = "propagated"  # beam_noise_std^2 (T^T T)^-1, the LS error covariance of eq. (eqn:99)


@dataclass
class LSConfig(EstimatorConfig):
    """Least squares, eq. (eqn:99), with the manufacturer's constant R by default."""

    _target_: str = "dvlprob.estimators.LeastSquares"
    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "ls"
    #: ``constant`` (r_std^2 I, the paper's) or ``propagated`` (beam_noise_std^2 (T^T T)^-1).
    covariance: LSCovariance = LSCovariance.constant
    #: Std of the constant R [m/s] (the manufacturer's figure).
    r_std: float = DVL_MANUFACTURER_STD
    #: Beam noise std [m/s] of the propagated R (the YAML ties it to ``dvl.noise_std``).
    beam_noise_std: float = DVL_MANUFACTURER_STD

    def check(self) -> None:
        one_of("estimator.covariance", self.covariance, tuple(c.value for c in LSCovariance))
        at_least("estimator.r_std", self.r_std, 0.0)
        at_least("estimator.beam_noise_std", self.beam_noise_std, 0.0)


@dataclass
class CalibratedLSConfig(LSConfig):
    """LS with the DVL's installation calibrated on the training pairs (``dvlprob.calibration.correction``),
    with its honest R by default."""

    _target_: str = "dvlprob.estimators.CalibratedLeastSquares"
    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "ls_calibrated"
    covariance: LSCovariance = LSCovariance.propagated
    #: ``mounting`` (scale factor and misalignment, the classical calibration) or ``linear`` (a 3x3
    #: matrix and an offset).
    correction: str = "mounting"

    def check(self) -> None:
        super().check()
        one_of("estimator.correction", self.correction, CORRECTIONS)


@dataclass
class TrainerConfig:
    """The shared torch training loop (``dvlprob.estimators.training``)."""

    #: ``adam`` (a budget of ``iterations`` steps) or ``lbfgs`` (full batch, to convergence: the
    #: largest gradient component below ``tolerance_grad`` or a change below ``tolerance_change``,
    #: at most ``iterations`` iterations).
    optimizer: str = "adam"
    tolerance_grad: float = 1e-5
    tolerance_change: float = 1e-9
    #: Adam's learning rate, betas and weight decay.
    lr: float = 0.1
    betas: List[float] = field(default_factory=lambda: [0.9, 0.999])
    weight_decay: float = 0.0
    #: Full-batch iterations (GP) or epochs (minibatch).
    iterations: int = 50
    #: Minibatch size; null = full batch.
    batch_size: Optional[int] = None
    #: Fraction of the training samples held out for validation (early stopping, BeamsNet's R).
    val_fraction: float = 0.0
    #: Early-stopping patience in epochs (needs val_fraction > 0); null = never stop early.
    patience: Optional[int] = None
    #: Seed of the initialisation, split and minibatch order (the YAML ties it to ``seed``).
    seed: int = 0

    def check(self) -> None:
        one_of("estimator.trainer.optimizer", self.optimizer, OPTIMIZERS)
        at_least("estimator.trainer.tolerance_grad", self.tolerance_grad, 0.0)
        at_least("estimator.trainer.tolerance_change", self.tolerance_change, 0.0)
        at_least("estimator.trainer.lr", self.lr, 0.0, strict=True)
        at_least("estimator.trainer.iterations", self.iterations, 1)
        at_least("estimator.trainer.weight_decay", self.weight_decay, 0.0)
        if len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"estimator.trainer.betas must be two numbers in [0, 1); got {list(self.betas)}")
        if self.batch_size is not None:
            at_least("estimator.trainer.batch_size", self.batch_size, 1)
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"estimator.trainer.val_fraction must lie in [0, 1); got {self.val_fraction!r}")
        if self.patience is not None:
            at_least("estimator.trainer.patience", self.patience, 1)


#: The GP fits' cap on L-BFGS iterations: the paper's MOGPR at n = 4400 converges in 47 from the
#: documented init; from its start (65 on every 4th ping) in 11-29 on all (benchmarks/mogpr_train.py).
GP_LBFGS_ITERATIONS = 100


def _gp_trainer() -> TrainerConfig:
    return TrainerConfig(optimizer="lbfgs", iterations=GP_LBFGS_ITERATIONS)


@dataclass
class GPConfig(EstimatorConfig):
    """What every exact multitask GP here shares (``dvlprob.estimators.mogpr.gp``): the summed
    ARD kernels, the noise model, the training engine and loop, the prediction cache."""

    #: The summed kernel terms, each a ScaleKernel: ``rbf``, ``matern32`` (Matern nu = 3/2), ``rq``.
    kernels: List[str] = field(default_factory=lambda: list(GP_KERNELS))
    #: One lengthscale per input dimension (automatic relevance determination).
    ard: bool = True
    #: Upper bound on every lengthscale in standardised input units (null: unbounded).
    max_lengthscale: Optional[float] = None
    #: ``shared`` (one sigma_n for all outputs) or ``per_task`` (gpytorch's default).
    noise: str = "per_task"
    #: ``exact``, ``sparse`` (inducing points: SGPR, or SVGP with minibatches of
    #: ``trainer.batch_size`` beyond memory), ``sgpr``/``svgp`` to force one, or ``auto`` (exact
    #: up to ``gp.EXACT_MAX_N`` training pings, sparse above; the choice is logged).
    inference: str = "auto"
    #: Inducing points of sparse inference, initialised by k-means on the training inputs.
    inducing: int = 512
    #: Exact inference with the fast exact path (``fast``) or plain gpytorch autograd (``gpytorch``).
    engine: str = "fast"
    #: Rank of the precomputed prediction cache; 0 = exact variance (O(n^2) per ping).
    cache_rank: int = 256
    #: Train on every k-th training ping (1 = all).
    subsample: int = 1
    #: A cold L-BFGS fit on the exact path first converges on every k-th of those pings, k = n //
    #: ``start_pings`` (so at least this many), then on all n from there, when k >= 2
    #: (``gp.subset_start``); null = from the documented init alone. On A-KIT 1-11 (n = 4400, every
    #: 4th ping) the fit on all then begins below Adam's 50-step loss (benchmarks/mogpr_train.py);
    #: on 122 pings (every 4th of every 9th) the noise of a 3-kernel ARD fit falls to its floor
    #: (1e-4 against 4e-3) and the fit on all 489 stays there.
    start_pings: Optional[int] = 1100
    #: Beam geometry (the YAML ties it to ``dvl.beam_pitch_deg``), and a recorded DVL's own beam
    #: unit vectors (4 x 3; the app passes ``dvl.beam_unit_vectors`` when set, ``dvl.beam_matrix``).
    beam_pitch_deg: float = DEFAULT_BEAM_PITCH_DEG
    beam_unit_vectors: Optional[List[Any]] = None
    #: L-BFGS to its criterion (issue 31), at most ``GP_LBFGS_ITERATIONS`` iterations.
    trainer: TrainerConfig = field(default_factory=_gp_trainer)

    def check(self) -> None:
        unknown = [k for k in self.kernels if k not in GP_KERNELS]
        if not self.kernels or unknown or len(set(self.kernels)) != len(self.kernels):
            raise ValueError(f"estimator.kernels must be a non-empty subset of {', '.join(GP_KERNELS)} without "
                             f"repeats; got {list(self.kernels)}")
        if self.max_lengthscale is not None:
            at_least("estimator.max_lengthscale", self.max_lengthscale, 0.0, strict=True)
        one_of("estimator.noise", self.noise, GP_NOISE)
        one_of("estimator.inference", self.inference, INFERENCE)
        if self.inference != "exact":
            at_least("estimator.inducing", self.inducing, 1)
        if self.inference == "svgp" and self.trainer.batch_size is None:
            raise ValueError("estimator.trainer.batch_size must be set for SVGP (minibatch) inference")
        one_of("estimator.engine", self.engine, ENGINES)
        at_least("estimator.cache_rank", self.cache_rank, 0)
        at_least("estimator.subsample", self.subsample, 1)
        if self.start_pings is not None:
            at_least("estimator.start_pings", self.start_pings, 1)
        check_beam_pitch("estimator.beam_pitch_deg", self.beam_pitch_deg)
        self.trainer.check()


@dataclass
class MOGPRConfig(GPConfig):
    """MOGPR (``dvlprob.estimators.mogpr``), the paper's inverse model beams -> velocity; the
    paper's model by default: three ARD kernels, zero mean, its hyperparameters fitted to
    convergence by L-BFGS (the paper's fit, Adam lr 0.1, betas (0.9, 0.999), 50 iterations:
    ``trainer.optimizer=adam trainer.iterations=50``). ``max_lengthscale`` with ``mean: ls``
    keeps the residual GP local, so off the data it returns to LS; ``beam_pitch_deg`` is used by
    the LS mean only."""

    _target_: str = "dvlprob.estimators.MOGPR"
    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "mogpr"
    #: ``zero`` (the paper) or ``ls``: the GP models the residual of the LS solution.
    mean: str = "zero"
    #: ``latent`` (the paper's cov(f*)) or ``predictive`` (latent + learned noise).
    covariance: str = "predictive"

    def check(self) -> None:
        super().check()
        one_of("estimator.mean", self.mean, MOGPR_MEANS)
        one_of("estimator.covariance", self.covariance, MOGPR_COVARIANCES)


@dataclass
class MOGPRSensorConfig(GPConfig):
    """MOGPRSensor (``dvlprob.estimators.mogpr.sensor``): the GP as the DVL's forward error
    model, velocity -> beam residual, inverted per ping by weighted Gauss-Newton. One noise
    level for the four beams by default (one transducer type; one factorisation per step)."""

    _target_: str = "dvlprob.estimators.MOGPRSensor"
    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "mogpr_sensor"
    #: ``shared``: one sigma_n for the four beams (one transducer type), or ``per_task``.
    noise: str = "shared"
    #: The GP's linear mean: ``common`` (eq. (eqn:7): one scale factor and one bias for all beams,
    #: so the weights' estimation error is common-mode and a common bias error stays out of the
    #: horizontal velocity), ``mounting`` (the same and the DVL's three misalignment angles, for
    #: an uncalibrated install) or ``per_beam`` (each beam its own A_i, c_i); the GP learns the rest.
    linear_mean: str = "common"
    #: ``bic``: kernel terms and common linear-mean weights (scale factor, bias) the data do not
    #: support are dropped after training (``gp.select_terms``, ``cache.supported_weights``; exact
    #: and SGPR inference, SVGP keeps every term), so that a constant systematic error is not
    #: modelled as structure fitted to the beam noise, nor a scale factor of 0 as a noisy
    #: estimate; ``transfer``: BIC's, then only the terms that lower the slow horizontal velocity
    #: error on held-out training trajectories (``estimator.mogpr.transfer``: labels whose own
    #: error is correlated in time give a term structure that does not carry over); ``none``
    #: keeps every term.
    term_selection: str = "bic"
    #: ``constant`` (one beam noise level) or ``speed`` (its std grows linearly with the speed,
    #: the profile fitted to the training residuals: where the DVL's noise grows with speed, an R
    #: that follows it).
    noise_model: str = "constant"
    #: The level of the beam noise in R: ``likelihood`` (the GP's sigma_n, which also holds the
    #: label's own error) or ``error_velocity`` (the beams' noise alone, from the training
    #: residuals' error velocity, ``MOGPRSensor.error_velocity_scale``: for labels with an error
    #: of their own, GT's).
    noise_level: str = "likelihood"
    #: Gauss-Newton stops when no ping's step exceeds ``gn_tolerance`` [m/s] or after
    #: ``gn_max_iterations``.
    gn_max_iterations: int = 10
    gn_tolerance: float = 1e-6

    def check(self) -> None:
        super().check()
        one_of("estimator.linear_mean", self.linear_mean, LINEAR_MEANS)
        one_of("estimator.term_selection", self.term_selection, TERM_SELECTION)
        one_of("estimator.noise_model", self.noise_model, NOISE_MODELS)
        one_of("estimator.noise_level", self.noise_level, NOISE_LEVELS)
        at_least("estimator.gn_max_iterations", self.gn_max_iterations, 1)
        at_least("estimator.gn_tolerance", self.gn_tolerance, 0.0, strict=True)


def _beamsnet_trainer() -> TrainerConfig:
    return TrainerConfig(lr=1e-3, iterations=300, batch_size=64, val_fraction=0.1, patience=30)


@dataclass
class BeamsNetConfig(EstimatorConfig):
    """BeamsNet (``dvlprob.estimators.beamsnet``): ``v2`` (DVL only, the paper's comparison)
    or ``v1`` (IMU windows); trained with Adam on the MSE, early stopping on a validation split."""

    _target_: str = "dvlprob.estimators.BeamsNet"
    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "beamsnet"
    #: ``v2`` (current + 3 past beams, the paper's comparison) or ``v1`` (IMU windows too).
    version: str = "v2"
    trainer: TrainerConfig = field(default_factory=_beamsnet_trainer)

    def check(self) -> None:
        one_of("estimator.version", self.version, BEAMSNET_VERSIONS)
        self.trainer.check()


def schema_tree(cls: type = EstimatorConfig) -> list[type[EstimatorConfig]]:
    """``cls`` and its subclasses, depth first in definition order: the estimator schemas and the
    parts they share (``GPConfig``)."""
    return [cls] + [c for sub in cls.__subclasses__() for c in schema_tree(sub)]


def schemas() -> dict[str, type[EstimatorConfig]]:
    """The built-in schemas by the class they build (their ``_target_``): every subclass of
    ``EstimatorConfig`` here that names one (``GPConfig`` is a part, not an estimator)."""
    return {target: cls for cls in schema_tree()
            if (target := next(f.default for f in dataclasses.fields(cls) if f.name == "_target_")) != MISSING}


def schema_name(cls: type[EstimatorConfig]) -> str:
    """The name a schema is registered under in the ``estimator`` group (``schema_<name>``), which
    an option's YAML lists in its defaults."""
    return f"schema_{cls.name}"


def build(cls: type, keys: dict[str, Any], base: Any = None) -> Any:
    """A dataclass ``cls`` from a dict of its keys, nested dataclass fields from dicts laid over
    the field's own default (``MOGPR(trainer={"iterations": 5})`` keeps the GP's L-BFGS) or given
    as instances; ``base``: the instance whose values the keys replace. An unknown key is a
    ValueError naming it."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(keys) - set(fields))
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown key(s) {', '.join(unknown)} (keys: {', '.join(fields)})")
    values = {}
    for name, value in keys.items():
        default = fields[name].default_factory() if fields[name].default_factory is not dataclasses.MISSING else None
        values[name] = build(type(default), value, default) if dataclasses.is_dataclass(default) and isinstance(value, dict) \
            else value
    return cls(**values) if base is None else dataclasses.replace(base, **values)


def check(keys: dict[str, Any]) -> None:
    """An ``estimator`` group config (its keys, as a dict): ``_target_`` and ``name`` set, and a
    built-in's keys against its schema."""
    for key in ("_target_", "name"):
        if not isinstance(keys.get(key), str) or not keys[key] or keys[key] == MISSING:
            raise ValueError(f"estimator.{key} must be set: an estimator's YAML names its class (_target_) and "
                             f"its name; got {keys.get(key)!r}")
    schema = schemas().get(keys["_target_"])
    if schema is not None:
        build(schema, keys).check()
