import torch

from dvlprob.config import TrainerConfig
from dvlprob.estimators.training import fit, split


def test_full_batch_adam_minimises_a_quadratic():
    w = torch.nn.Linear(1, 1, bias=False)
    hist = fit(w, lambda _: (w.weight - 3.0).pow(2).sum(), TrainerConfig(lr=0.1, iterations=300))
    assert abs(float(w.weight.detach()) - 3.0) < 1e-3 and len(hist.loss) == 300


def test_early_stopping_restores_the_best_epoch():
    """Training pulls p towards 3, validation towards 1: validation improves, then worsens."""
    p = torch.nn.Parameter(torch.zeros(()))
    module = torch.nn.Module()
    module.p = p
    x = torch.zeros(64, 1)

    def loss(batch):
        target = 3.0 if module.training else 1.0
        return (p - target) ** 2 + 0.0 * batch[0].sum()

    cfg = TrainerConfig(lr=0.05, iterations=500, batch_size=64, val_fraction=0.25, patience=5)
    hist = fit(module, loss, cfg, data=(x,))
    assert len(hist.loss) < 500  # stopped early
    assert hist.best_epoch == len(hist.val_loss) - 1 - cfg.patience
    assert float((p.detach() - 1.0) ** 2) == min(hist.val_loss)  # the best epoch's state is back
    assert abs(float(p.detach()) - 1.0) < 0.1


def test_split_is_seeded_and_disjoint():
    a, b = split(100, 0.25, 3)
    a2, b2 = split(100, 0.25, 3)
    assert torch.equal(a, a2) and torch.equal(b, b2) and len(b) == 25
    assert not set(a.tolist()) & set(b.tolist())
