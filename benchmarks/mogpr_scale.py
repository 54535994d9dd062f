"""MOGPR and MOGPRSensor at scale: training time, velocity RMSE, 2-sigma coverage and per-ping
predict latency against the number of training pings, exact beside sparse, in one run.

    .venv/bin/python benchmarks/mogpr_scale.py [--n 1100 4400 20000 50000] [--inducing 256 512 1024]
        [--estimators mogpr_sensor mogpr] [--csv runs/mogpr_scale.csv] [--figure benchmarks/mogpr_scale.png]
    .venv/bin/python benchmarks/mogpr_scale.py --akit ../shared/data/A-KIT --inducing 512

``--akit``: the paper's split instead (train 1-11, n = 4400; RMSE and coverage on 12 and 13
separately), exact beside sparse, with the training-time ratio.

Data: the built-in simulator's long missions (13 trajectories of ``--duration`` s; 1-11 train,
12-13 test), beams with the paper's bias 0.011 m/s and noise 0.02 m/s, so no private data is
needed to reach n = 50,000. Smaller n are nested random subsets of the training pings. The exact
model runs where its training buffers fit in memory (``exact_gib``); above that the row says how
much it would need. Each model trains with the configured defaults (50 Adam iterations). Rows
print the process's peak resident memory so far (rows run in increasing n per estimator).
"""

from __future__ import annotations

import argparse
import csv
import resource
import time
from pathlib import Path

import numpy as np
import torch

from mogpr_sensor import latency_ms  # the same one-ping timing (beside this script)
from mogpr_train import pings  # the same A-KIT pings as the other benchmarks
from dvlprob.config import SimConfig
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import simulate_beams
from dvlprob.estimators import MOGPR, MOGPRSensor

ESTIMATORS = {"mogpr": MOGPR, "mogpr_sensor": MOGPRSensor}
#: Memory the benchmark lets an exact model use (of the 24 GiB machine, leaving the rest to the
#: data, the posterior cache and the OS).
MEMORY_BUDGET_GIB = 18.0
LATENCY_PINGS = 200
GIB = 2**30


def exact_gib(n: int, cfg) -> float:
    """Training buffers of the fast exact path (``fast.ExactNLL``): K, A, one Cholesky factor per
    noise level, two per kernel term but one for RBF, and the RQ log scratch, each n x n float64."""
    levels = 1 if cfg.noise == "shared" else 4
    per_term = sum(1 if k == "rbf" else 2 for k in cfg.kernels) + ("rq" in cfg.kernels)
    return (2 + levels + per_term) * n * n * 8 / GIB


def missions(duration: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    cfg = SimConfig(duration_s=duration)
    trajs = [simulate_trajectory(k, cfg) for k in range(1, 14)]
    beams = [simulate_beams(t.dvl.v, 0.011, 0.0, 0.02, np.random.default_rng([seed, t.number])) for t in trajs]
    v = [t.dvl.v for t in trajs]
    return np.concatenate(beams[:11]), np.concatenate(v[:11]), np.concatenate(beams[11:]), np.concatenate(v[11:])


def scores(est, beams: np.ndarray, v: np.ndarray) -> dict:
    v_hat, cov = est.predict(beams)
    err = v_hat - v
    cover = (np.abs(err) < 2 * np.sqrt(np.diagonal(cov, 0, 1, 2))).mean(0)
    return {"rmse_norm": float(np.sqrt((err ** 2).sum(1).mean())), "coverage_min": float(cover.min()),
            "coverage_max": float(cover.max())}


def evaluate(name: str, inference: str, m: int | None, beams, v, tests: dict[str, tuple]) -> dict:
    """Train one model; score it on each test set (``{label: (beams, v)}``; the first one's
    scores are unprefixed) and time its per-ping predict."""
    est = ESTIMATORS[name](inference=inference, **({"inducing": m} if m else {}))
    t0 = time.perf_counter()
    est.fit(beams, v)
    row = {"estimator": name, "n": len(beams), "inference": est.inference, "m": m or "",
           "train_s": time.perf_counter() - t0}
    for i, (label, (b, vt)) in enumerate(tests.items()):
        row.update({(k if i == 0 else f"{label}_{k}"): x for k, x in scores(est, b, vt).items()})
    first = next(iter(tests.values()))[0]
    row["latency_median_ms"], row["latency_p95_ms"] = latency_ms(est, first[:LATENCY_PINGS])
    row["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / GIB  # the process's peak so far
    return row


def show(row: dict) -> None:
    if "skipped" in row:
        print(f"{row['estimator']:>12} n={row['n']:>6} {'exact':>5}        {row['skipped']}", flush=True)
        return
    print(f"{row['estimator']:>12} n={row['n']:>6} {row['inference']:>5} m={row['m']!s:>5}  train {row['train_s']:8.1f} s  "
          f"RMSE {row['rmse_norm']:.5f}  2-sigma coverage {row['coverage_min']:.3f}-{row['coverage_max']:.3f}  "
          f"predict median {row['latency_median_ms']:.2f} ms, p95 {row['latency_p95_ms']:.2f} ms  "
          f"peak RSS so far {row['peak_rss_gib']:.1f} GiB", flush=True)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, name in zip(axes, ESTIMATORS):
        done = [r for r in rows if r["estimator"] == name and "train_s" in r]
        for label in dict.fromkeys((r["inference"], r["m"]) for r in done):
            pts = sorted((r["n"], r["train_s"]) for r in done if (r["inference"], r["m"]) == label)
            ax.loglog(*zip(*pts), "o-", label=label[0] if label[0] == "exact" else f"{label[0]} m={label[1]}")
        ax.set_title(name)
        ax.set_xlabel("training pings n")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    axes[0].set_ylabel("training time [s] (50 iterations)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", nargs="+", type=int, default=[1100, 4400, 20000, 50000])
    parser.add_argument("--inducing", nargs="+", type=int, default=[256, 512, 1024])
    parser.add_argument("--estimators", nargs="+", choices=list(ESTIMATORS), default=list(ESTIMATORS))
    parser.add_argument("--duration", type=float, default=4600.0, help="seconds per simulated mission")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--csv", type=Path, default=Path("runs/mogpr_scale.csv"))
    parser.add_argument("--figure", type=Path, default=Path("runs/mogpr_scale.png"))
    parser.add_argument("--akit", type=Path, help="A-KIT root: the paper's split instead of the simulator")
    args = parser.parse_args()
    if args.akit:
        return akit(args)
    t0 = time.perf_counter()
    beams, v, test_beams, test_v = missions(args.duration, args.seed)
    print(f"simulated {len(beams)} training and {len(test_beams)} test pings in {time.perf_counter() - t0:.0f} s; "
          f"float64, {torch.get_num_threads()} threads", flush=True)
    order = np.random.default_rng(args.seed).permutation(len(beams))
    rows = []
    for name in args.estimators:
        cfg = ESTIMATORS[name]().cfg
        for n in args.n:
            if n > len(beams):
                raise SystemExit(f"--n {n} exceeds the {len(beams)} simulated training pings (raise --duration)")
            sub = order[:n]
            need = exact_gib(n, cfg)
            if need <= MEMORY_BUDGET_GIB:
                rows.append(evaluate(name, "exact", None, beams[sub], v[sub], {"test": (test_beams, test_v)}))
            else:
                rows.append({"estimator": name, "n": n, "inference": "exact",
                             "skipped": f"not run: its training buffers need {need:.0f} GiB (budget {MEMORY_BUDGET_GIB:.0f} GiB)"})
            show(rows[-1])
            for m in args.inducing:
                rows.append(evaluate(name, "sparse", m, beams[sub], v[sub], {"test": (test_beams, test_v)}))
                show(rows[-1])
    args.csv.parent.mkdir(parents=True, exist_ok=True)
    with args.csv.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        writer.writeheader()
        writer.writerows(rows)
    figure(rows, args.figure)
    for name in args.estimators:  # the done-when ratios, from the rows above
        exact = {r["n"]: r for r in rows if r["estimator"] == name and r["inference"] == "exact" and "train_s" in r}
        for r in rows:
            if r["estimator"] == name and r["inference"] != "exact" and r["n"] in exact:
                e = exact[r["n"]]
                print(f"{name} n={r['n']} m={r['m']}: sparse / exact RMSE {r['rmse_norm'] / e['rmse_norm']:.3f}, "
                      f"training {e['train_s'] / r['train_s']:.1f}x faster")
        ref = exact.get(4400)
        for r in rows:
            if ref and r["estimator"] == name and r["n"] > 4400 and "train_s" in r:
                print(f"{name} n={r['n']} {r['inference']} m={r['m']}: RMSE / exact on the 4400 subsample "
                      f"{r['rmse_norm'] / ref['rmse_norm']:.3f}, training {r['train_s'] / 60:.1f} min")
    print(f"wrote {args.csv} and {args.figure}")


def akit(args: argparse.Namespace) -> None:
    beams, v = pings(str(args.akit), range(1, 12))
    tests = {f"traj{k}": pings(str(args.akit), [k]) for k in (12, 13)}
    print(f"A-KIT: n = {len(beams)} training pings (1-11), bias 0.011, noise 0.02; float64, "
          f"{torch.get_num_threads()} threads", flush=True)
    for name in args.estimators:
        exact = evaluate(name, "exact", None, beams, v, tests)
        print(f"{name} exact: train {exact['train_s']:.1f} s, predict median {exact['latency_median_ms']:.2f} ms, "
              f"p95 {exact['latency_p95_ms']:.2f} ms", flush=True)
        for m in args.inducing:
            r = evaluate(name, "sparse", m, beams, v, tests)
            print(f"{name} sparse m={m}: train {r['train_s']:.1f} s ({exact['train_s'] / r['train_s']:.1f}x faster), "
                  f"predict median {r['latency_median_ms']:.2f} ms, p95 {r['latency_p95_ms']:.2f} ms", flush=True)
            for k in (12, 13):
                key = "" if k == 12 else "traj13_"
                print(f"    T{k}: RMSE norm sparse {r[key + 'rmse_norm']:.5f} / exact {exact[key + 'rmse_norm']:.5f} = "
                      f"{r[key + 'rmse_norm'] / exact[key + 'rmse_norm']:.4f}; 2-sigma coverage sparse "
                      f"{r[key + 'coverage_min']:.3f}-{r[key + 'coverage_max']:.3f}, exact "
                      f"{exact[key + 'coverage_min']:.3f}-{exact[key + 'coverage_max']:.3f}", flush=True)


if __name__ == "__main__":
    main()
