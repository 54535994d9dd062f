"""One torch training loop for every learned estimator (GP hyperparameters, BeamsNet):
optimiser, iterations/epochs, seed, validation split, early stopping, progress bar.

``estimator.trainer.optimizer``: ``adam`` (a budget of ``iterations`` steps, minibatches or full
batch) or ``lbfgs`` (full batch only: torch.optim.LBFGS with a strong-Wolfe line search, stopped
by its convergence criterion, the largest gradient component below ``tolerance_grad`` or the loss
or step changing by less than ``tolerance_change``, or after ``iterations`` iterations; Nocedal &
Wright 2006, ch. 7, as BoTorch's ``fit_gpytorch_mll`` fits a GP with L-BFGS-B)."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import torch
from tqdm import tqdm

from dvlprob.config import TrainerConfig

Batch = tuple[torch.Tensor, ...]


#: L-BFGS's memory: the curvature pairs it keeps (Nocedal & Wright 2006 suggest 3-20; a GP's
#: 10-40 hyperparameters).
LBFGS_HISTORY = 20
#: Loss evaluations L-BFGS may spend per iteration on its line search, on average.
LBFGS_EVALS_PER_ITERATION = 2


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

    def record(self) -> dict[str, Any]:
        """metrics.json's ``training``: {optimizer, iterations, factorisations, loss, converged,
        warm_start, start, seconds}; the loss is the lowest evaluated (L-BFGS's accepted steps only
        lower it)."""
        return {"optimizer": self.optimizer, "iterations": self.iterations, "factorisations": self.evaluations,
                "loss": min(self.loss) if self.optimizer == "lbfgs" and self.loss else (self.loss[-1] if self.loss else None),
                "converged": self.converged, "warm_start": self.warm_start, "start": self.start, "seconds": self.seconds}


def split(n: int, val_fraction: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Seeded random train/validation index split."""
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    n_val = int(round(val_fraction * n))
    return perm[n_val:], perm[:n_val]


def fit(module: torch.nn.Module, loss_fn: Callable[[Optional[Batch]], torch.Tensor], cfg: TrainerConfig,
        data: Optional[Batch] = None, progress: bool = False, desc: str = "train") -> History:
    """Minimise ``loss_fn`` over ``module``'s trainable parameters.

    ``data=None``: full-batch optimisation (``loss_fn(None)``, one step per iteration), as for
    the GP marginal likelihood. Otherwise ``data`` is a tuple of tensors with a leading sample
    axis, split into train/validation by ``cfg.val_fraction``; each epoch visits the train part
    in shuffled minibatches. With a validation part the best epoch's state is restored and
    training stops after ``cfg.patience`` epochs without improvement.
    """
    torch.manual_seed(cfg.seed)
    params = [p for p in module.parameters() if p.requires_grad]
    if cfg.optimizer == "lbfgs":
        if data is not None:
            raise ValueError("estimator.trainer.optimizer=lbfgs takes the full batch: a minibatch model trains with adam")
        return fit_lbfgs(module, params, loss_fn, cfg)
    opt = torch.optim.Adam(params, lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay)
    hist, start = History(), time.perf_counter()
    if data is not None:
        train_idx, val_idx = split(len(data[0]), cfg.val_fraction, cfg.seed)
    best_val, best_state, stale = float("inf"), None, 0
    bar = tqdm(range(cfg.iterations), desc=desc, disable=not progress)
    for epoch in bar:
        module.train()
        if data is None:
            opt.zero_grad()
            loss = loss_fn(None)
            loss.backward()
            opt.step()
            hist.loss.append(float(loss.detach()))
        else:
            order = train_idx[torch.randperm(len(train_idx))]
            total = 0.0
            for chunk in order.split(cfg.batch_size or len(order)):
                opt.zero_grad()
                loss = loss_fn(tuple(x[chunk] for x in data))
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(chunk)
            hist.loss.append(total / len(order))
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
    module.eval()
    hist.seconds = time.perf_counter() - start
    hist.iterations = hist.evaluations = len(hist.loss)
    return hist


def fit_lbfgs(module: torch.nn.Module, params: list[torch.Tensor], loss_fn: Callable[[Optional[Batch]], torch.Tensor],
              cfg: TrainerConfig) -> History:
    """Full-batch L-BFGS with a strong-Wolfe line search to its convergence criterion (module
    docstring); ``converged`` is False when it stopped on ``cfg.iterations`` or its evaluations."""
    hist, start = History(optimizer="lbfgs"), time.perf_counter()
    max_eval = LBFGS_EVALS_PER_ITERATION * cfg.iterations
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=cfg.iterations, max_eval=max_eval, history_size=LBFGS_HISTORY,
                            tolerance_grad=cfg.tolerance_grad, tolerance_change=cfg.tolerance_change,
                            line_search_fn="strong_wolfe")
    module.train()

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = loss_fn(None)
        loss.backward()
        hist.loss.append(float(loss.detach()))
        return loss

    opt.step(closure)
    state = opt.state[params[0]]
    hist.iterations, hist.evaluations = int(state["n_iter"]), int(state["func_evals"])
    hist.converged = hist.iterations < cfg.iterations and hist.evaluations < max_eval
    module.eval()
    hist.seconds = time.perf_counter() - start
    return hist
