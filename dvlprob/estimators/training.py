"""One torch training loop for every learned estimator (GP hyperparameters, BeamsNet):
optimiser, iterations/epochs, seed, validation split, early stopping, progress bar.

``estimator.trainer.optimizer``: ``adam`` (a budget of ``iterations`` steps, minibatches or full
batch) or ``lbfgs`` (full batch only: torch.optim.LBFGS with a strong-Wolfe line search, stopped
by its convergence criterion, the largest gradient component below ``tolerance_grad`` or the loss
or step changing by less than ``tolerance_change``, or after ``iterations`` iterations; Nocedal &
Wright 2006, ch. 7, as BoTorch's ``fit_gpytorch_mll`` fits a GP with L-BFGS-B).

A fit never dies on a point it tries. A loss that cannot be evaluated there (a Cholesky of a matrix
that is not positive definite, a non-finite loss or gradient) is a rejected step: L-BFGS's line
search is given ``REJECTED_LOSS`` with a zero gradient and backs off, Adam skips the step (BoTorch
treats NotPSDError the same way). Where L-BFGS cannot go on (its last trial rejected, or an error
it did not survive), it resumes from the best parameters it saw with ``jitter`` applied (a GP's
noise floor raised, jitter on the diagonal of K + sigma^2 I), then, if need be, falls back to Adam
from there; each fallback is logged as a warning and recorded (``History.fallback``), and a fit
that needed one is not ``converged``."""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import torch
from linear_operator.utils.errors import NotPSDError
from tqdm import tqdm

from dvlprob.config import TrainerConfig

Batch = tuple[torch.Tensor, ...]


#: L-BFGS's memory: the curvature pairs it keeps (Nocedal & Wright 2006 suggest 3-20; a GP's
#: 10-40 hyperparameters).
LBFGS_HISTORY = 20
#: Loss evaluations L-BFGS may spend per iteration on its line search, on average.
LBFGS_EVALS_PER_ITERATION = 2
#: The loss a rejected trial point reports: finite, because torch's strong-Wolfe line search
#: interpolates cubically between its bracket's losses and turns an infinite one into NaN steps
#: (measured: a rejected point at +inf left every parameter NaN; at this value it backs off), and
#: far above any NLL or MSE a fit meets.
REJECTED_LOSS = 1e30
#: Adam's step size after a rejected full-batch point: halved, as a backtracking line search does.
ADAM_BACKOFF = 0.5
#: What a loss raises at a point where it cannot be evaluated.
FAILURES = (torch.linalg.LinAlgError, NotPSDError)

log = logging.getLogger(__name__)


class Rejected(Exception):
    """A trial point whose loss or gradient is not finite."""


@dataclass
class History:
    """What a fit did: the loss of every evaluation, the validation loss per epoch, the best
    epoch, seconds, and for ``record`` the optimiser, iterations, loss evaluations (for a GP, its
    factorisations), whether it converged (L-BFGS's criterion; None for Adam's budget), the
    model it started from (``warm_start``, None: the documented init) and the fit on a subset of
    the data that it started from (``start``, a GP's ``subset_start``: its own factorisations,
    loss, convergence and seconds, which ``seconds`` includes)."""

    loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    best_epoch: int = -1
    seconds: float = 0.0
    optimizer: str = "adam"
    iterations: int = 0
    evaluations: int = 0
    converged: bool | None = None
    warm_start: str | None = None
    start: dict[str, Any] | None = None
    #: Trial points rejected (``Rejected``, ``FAILURES``), and the fallbacks taken, in order:
    #: ``jitter`` (L-BFGS again from the best point with jitter), ``adam``, ``best`` (the best
    #: point seen restored, where even Adam could not go on).
    rejected: int = 0
    fallback: list[str] = field(default_factory=list)

    def record(self) -> dict[str, Any]:
        """metrics.json's ``training``: {optimizer, iterations, factorisations, loss, converged,
        warm_start, start, seconds, rejected, fallback}; the loss is the lowest evaluated (L-BFGS's
        accepted steps only lower it; rejected points are not losses)."""
        losses = [x for x in self.loss if math.isfinite(x)]
        return {"optimizer": self.optimizer, "iterations": self.iterations, "factorisations": self.evaluations,
                "loss": min(losses) if self.optimizer == "lbfgs" and losses else (losses[-1] if losses else None),
                "converged": self.converged, "warm_start": self.warm_start, "start": self.start, "seconds": self.seconds,
                "rejected": self.rejected, "fallback": self.fallback or None}


def split(n: int, val_fraction: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Seeded random train/validation index split."""
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    n_val = int(round(val_fraction * n))
    return perm[n_val:], perm[:n_val]


def evaluate(loss_fn: Callable[[Optional[Batch]], torch.Tensor], batch: Optional[Batch], params: list[torch.Tensor]
             ) -> torch.Tensor:
    """The loss at the current parameters with its gradient; ``Rejected`` where the loss cannot be
    evaluated there (``FAILURES``) or it or its gradient is not finite."""
    try:
        loss = loss_fn(batch)
        if not torch.isfinite(loss):
            raise Rejected(f"loss {float(loss)}")
        loss.backward()
    except FAILURES as e:
        raise Rejected(str(e).splitlines()[0]) from e
    if any(p.grad is not None and not torch.isfinite(p.grad).all() for p in params):
        raise Rejected("non-finite gradient")
    return loss


def fit(module: torch.nn.Module, loss_fn: Callable[[Optional[Batch]], torch.Tensor], cfg: TrainerConfig,
        data: Optional[Batch] = None, progress: bool = False, desc: str = "train",
        jitter: Callable[[], None] | None = None) -> History:
    """Minimise ``loss_fn`` over ``module``'s trainable parameters.

    ``data=None``: full-batch optimisation (``loss_fn(None)``, one step per iteration), as for
    the GP marginal likelihood. Otherwise ``data`` is a tuple of tensors with a leading sample
    axis, split into train/validation by ``cfg.val_fraction``; each epoch visits the train part
    in shuffled minibatches. With a validation part the best epoch's state is restored and
    training stops after ``cfg.patience`` epochs without improvement. A rejected step is skipped
    (module docstring); ``jitter`` is what L-BFGS applies before it resumes from its best point.
    """
    torch.manual_seed(cfg.seed)
    params = [p for p in module.parameters() if p.requires_grad]
    if cfg.optimizer == "lbfgs":
        if data is not None:
            raise ValueError("estimator.trainer.optimizer=lbfgs takes the full batch: a minibatch model trains with adam")
        return fit_lbfgs(module, params, loss_fn, cfg, jitter)
    return fit_adam(module, params, loss_fn, cfg, data, progress, desc, History())


def fit_adam(module: torch.nn.Module, params: list[torch.Tensor], loss_fn: Callable[[Optional[Batch]], torch.Tensor],
             cfg: TrainerConfig, data: Optional[Batch], progress: bool, desc: str, hist: History) -> History:
    """``fit``'s Adam loop, recording into ``hist``. Full batch, a rejected point sends it back to
    the best point seen with its step size times ``ADAM_BACKOFF``, and it ends at the best point if
    it met one; a rejected minibatch is skipped, and parameters that are no longer finite end the
    fit at the best epoch's state (``best``)."""
    opt = torch.optim.Adam(params, lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay)
    start = time.perf_counter()
    best_loss, best_params, steps = float("inf"), None, 0
    if data is not None:
        train_idx, val_idx = split(len(data[0]), cfg.val_fraction, cfg.seed)
    best_val, best_state, stale = float("inf"), None, 0
    bar = tqdm(range(cfg.iterations), desc=desc, disable=not progress)
    for epoch in bar:
        module.train()
        steps += 1
        if data is None:
            opt.zero_grad()
            try:
                loss = float(evaluate(loss_fn, None, params).detach())
            except Rejected as e:
                hist.rejected += 1
                hist.loss.append(float("nan"))
                if best_params is None:
                    log.warning("%s: its first point is rejected (%s)", desc, e)
                    break
                log.warning("%s: step %d rejected (%s); back to the best point with a smaller step", desc, epoch, e)
                restore(params, best_params)
                for group in opt.param_groups:
                    group["lr"] *= ADAM_BACKOFF
                continue
            if loss < best_loss:
                best_loss, best_params = loss, [p.detach().clone() for p in params]
            opt.step()
            hist.loss.append(loss)
        else:
            order = train_idx[torch.randperm(len(train_idx))]
            total, seen = 0.0, 0
            for chunk in order.split(cfg.batch_size or len(order)):
                opt.zero_grad()
                try:
                    loss = evaluate(loss_fn, tuple(x[chunk] for x in data), params)
                except Rejected as e:
                    hist.rejected += 1
                    log.warning("%s: a minibatch step of epoch %d rejected (%s); skipped", desc, epoch, e)
                    continue
                opt.step()
                total, seen = total + float(loss.detach()) * len(chunk), seen + len(chunk)
            hist.loss.append(total / seen if seen else float("nan"))
            if not all(torch.isfinite(p).all() for p in params):
                log.warning("%s: parameters not finite after epoch %d; the best epoch's state kept", desc, epoch)
                hist.fallback.append("best")
                break
            if len(val_idx):
                module.eval()
                with torch.no_grad():
                    val = float(loss_fn(tuple(x[val_idx] for x in data)))
                hist.val_loss.append(val)
                if val < best_val:
                    best_val, best_state, stale, hist.best_epoch = val, copy.deepcopy(module.state_dict()), 0, epoch
                else:
                    stale += 1
                    if cfg.patience is not None and stale >= cfg.patience:
                        break
        bar.set_postfix(loss=f"{hist.loss[-1]:.4g}")
    if best_state is not None:
        module.load_state_dict(best_state)
    elif best_params is not None and (hist.rejected or not all(torch.isfinite(p).all() for p in params)):
        with torch.no_grad():  # a full-batch fit that met rejected points ends at the best it saw
            for p, b in zip(params, best_params):
                p.copy_(b)
    module.eval()
    hist.seconds += time.perf_counter() - start
    hist.iterations += steps
    hist.evaluations += steps
    return hist


def fit_lbfgs(module: torch.nn.Module, params: list[torch.Tensor], loss_fn: Callable[[Optional[Batch]], torch.Tensor],
              cfg: TrainerConfig, jitter: Callable[[], None] | None = None) -> History:
    """Full-batch L-BFGS with a strong-Wolfe line search to its convergence criterion (module
    docstring); ``converged`` is False when it stopped on ``cfg.iterations`` or its evaluations, or
    needed a fallback: L-BFGS again from the best point after ``jitter``, then Adam."""
    hist, start = History(optimizer="lbfgs"), time.perf_counter()
    best: dict[str, Any] = {"loss": float("inf"), "params": None}
    max_eval = LBFGS_EVALS_PER_ITERATION * cfg.iterations
    module.train()
    attempts = ["lbfgs"] + (["jitter"] if jitter is not None else [])
    for attempt in attempts:
        if attempt == "jitter":
            log.warning("L-BFGS cannot go on (%d trial point(s) rejected): it resumes from the best point (loss %.6g) "
                        "with jitter", hist.rejected, best["loss"])
            hist.fallback.append("jitter")
            restore(params, best["params"])
            jitter()
            best["loss"] = float("inf")  # the jittered loss is another function
        opt = torch.optim.LBFGS(params, lr=1.0, max_iter=cfg.iterations, max_eval=max_eval, history_size=LBFGS_HISTORY,
                                tolerance_grad=cfg.tolerance_grad, tolerance_change=cfg.tolerance_change,
                                line_search_fn="strong_wolfe")
        last = {"rejected": False}

        def closure() -> torch.Tensor:
            opt.zero_grad()
            try:
                loss = evaluate(loss_fn, None, params)
            except Rejected:
                hist.rejected += 1
                last["rejected"] = True
                hist.loss.append(float("nan"))
                for p in params:
                    p.grad = torch.zeros_like(p)
                return torch.tensor(REJECTED_LOSS, dtype=params[0].dtype)
            last["rejected"] = False
            value = float(loss.detach())
            hist.loss.append(value)
            if value < best["loss"]:
                best["loss"], best["params"] = value, [p.detach().clone() for p in params]
            return loss

        try:
            opt.step(closure)
            failed = last["rejected"] or not all(torch.isfinite(p).all() for p in params)
        except Exception as e:  # the line search's own arithmetic on a rejected bracket
            log.warning("L-BFGS stopped: %s", e)
            failed = True
        state = opt.state[params[0]]
        hist.iterations += int(state.get("n_iter", 0))
        hist.evaluations += int(state.get("func_evals", 0))
        if not failed or best["params"] is None:
            break
    else:
        restore(params, best["params"])
        log.warning("L-BFGS cannot go on: Adam from its best point (loss %.6g)", best["loss"])
        hist.fallback.append("adam")
        fit_adam(module, params, loss_fn, cfg, None, False, "adam fallback", hist)
        hist.optimizer = "lbfgs"
    hist.converged = not hist.fallback and hist.iterations < cfg.iterations and hist.evaluations < max_eval
    if failed and not hist.fallback and best["params"] is not None:  # nothing to fall back to: the best point seen
        restore(params, best["params"])
        hist.fallback.append("best")
        hist.converged = False
    module.eval()
    hist.seconds = time.perf_counter() - start
    return hist


def restore(params: list[torch.Tensor], values: list[torch.Tensor] | None) -> None:
    """Set ``params`` to ``values`` (a point a fit saw), in place."""
    if values is not None:
        with torch.no_grad():
            for p, v in zip(params, values):
                p.copy_(v)
