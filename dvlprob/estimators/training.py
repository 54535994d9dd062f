"""One torch training loop for every learned estimator (GP hyperparameters, BeamsNet):
optimiser, iterations/epochs, seed, validation split, early stopping, progress bar."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import torch
from tqdm import tqdm

from dvlprob.config import TrainerConfig

Batch = tuple[torch.Tensor, ...]


@dataclass
class History:
    loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    best_epoch: int = -1
    seconds: float = 0.0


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
    return hist
