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


def test_lbfgs_converges_on_the_rosenbrock_valley_and_says_so():
    """L-BFGS with its strong-Wolfe line search reaches the minimum (1, 1) of the Rosenbrock
    function, stops on its criterion (converged, fewer iterations than allowed) and counts its
    evaluations; with too few iterations it says it did not converge. Adam's record is a budget
    (converged None)."""
    p = torch.nn.Parameter(torch.tensor([-1.2, 1.0], dtype=torch.float64))
    module = torch.nn.Module()
    module.p = p

    def rosenbrock(_):
        return (1 - p[0]) ** 2 + 100 * (p[1] - p[0] ** 2) ** 2

    hist = fit(module, rosenbrock, TrainerConfig(optimizer="lbfgs", iterations=200))
    assert torch.allclose(p.detach(), torch.ones(2, dtype=torch.float64), atol=1e-3), p
    rec = hist.record()
    assert rec["converged"] and rec["optimizer"] == "lbfgs" and rec["iterations"] < 200
    assert rec["factorisations"] == len(hist.loss) >= rec["iterations"] and rec["loss"] < 1e-8
    p.data = torch.tensor([-1.2, 1.0], dtype=torch.float64)
    assert fit(module, rosenbrock, TrainerConfig(optimizer="lbfgs", iterations=3)).record()["converged"] is False
    assert fit(module, rosenbrock, TrainerConfig(iterations=5)).record()["converged"] is None


def test_lbfgs_takes_the_full_batch_only():
    w = torch.nn.Linear(1, 1)
    try:
        fit(w, lambda b: w(b[0]).sum(), TrainerConfig(optimizer="lbfgs"), data=(torch.zeros(4, 1),))
    except ValueError as e:
        assert "estimator.trainer.optimizer" in str(e)
    else:
        raise AssertionError("lbfgs on minibatches did not raise")


def test_timings_are_exclusive_and_an_absorbing_phase_keeps_its_inner_time(monkeypatch):
    """A fake clock: 'filter' inside 'oracle' (absorbing) counts as oracle; 'filter' inside
    'labels' (not absorbing) counts as filter, and labels keeps only its own time."""
    from dvlprob import timings

    now = [0.0]
    monkeypatch.setattr(timings.time, "perf_counter", lambda: now[0])
    t = timings.Timings()
    with t.active():
        with timings.phase("labels"):
            now[0] += 1.0
            with timings.phase("filter"):
                now[0] += 2.0
            now[0] += 0.5
        with timings.phase("oracle", absorb=True):
            with timings.phase("filter"):
                now[0] += 4.0
    assert t.as_json() == {"labels": 1.5, "filter": 2.0, "oracle": 4.0}
    with timings.phase("load"):  # no active Timings: nothing recorded, nothing raised
        now[0] += 1.0
    assert t.as_json() == {"labels": 1.5, "filter": 2.0, "oracle": 4.0}
