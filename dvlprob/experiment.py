"""One job: trajectories -> synthetic beams -> estimator -> metrics -> metrics.json and MLflow."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from dvlprob import tracking
from dvlprob.config import Config
from dvlprob.data import Trajectory, load_split, resolve_root
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators import build_estimator
from dvlprob.metrics import velocity_rmse

log = logging.getLogger(__name__)
#: Random-stream tag of the beam noise, so it never shares a stream with the simulator's.
BEAM_NOISE_STREAM = 1


def synthesize_beams(traj: Trajectory, cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """Beams of eq. (eqn:7) from the configured truth velocity, seeded by (seed, trajectory).

    Returns beams (M, 4) and the target velocity (M, 3)."""
    v = traj.velocity(cfg.data.truth)
    rng = np.random.default_rng([BEAM_NOISE_STREAM, cfg.seed, traj.number])
    beams = simulate_beams(v, cfg.dvl.bias, cfg.dvl.scale_factor, cfg.dvl.noise_std, rng,
                           janus_matrix(cfg.dvl.beam_pitch_deg))
    return beams, v


def rmse_table(metrics: dict[str, Any]) -> str:
    rows = [f"{'traj':>5} {'x':>8} {'y':>8} {'z':>8} {'norm':>8}   velocity RMSE [m/s], {metrics['estimator']}"]
    for n, m in metrics["trajectories"].items():
        r = m["velocity_rmse"]
        rows.append(f"{n:>5} {r['x']:8.4f} {r['y']:8.4f} {r['z']:8.4f} {r['norm']:8.4f}")
    return "\n".join(rows)


def run(cfg: Config, out_dir: Path, params: dict[str, Any]) -> dict[str, Any]:
    """Run one configuration; ``params`` is the resolved config as a plain dict (for MLflow).

    ``metrics.json`` is rewritten after every test trajectory, so a failure keeps what was done.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics_path = out_dir / "metrics.json"
    root = resolve_root(cfg.data)
    log.info("data from %s", root)
    train, test = load_split(cfg.data, root, progress=cfg.progress)
    estimator = build_estimator(cfg.estimator, cfg.dvl.beam_pitch_deg)
    metrics: dict[str, Any] = {"estimator": estimator.name, "trajectories": {}}
    with tracking.start_run(cfg.tracking, params, tags={"estimator": estimator.name}) as mlrun:
        pairs = [synthesize_beams(t, cfg) for t in train]
        start = time.perf_counter()
        estimator.fit(np.concatenate([b for b, _ in pairs]), np.concatenate([v for _, v in pairs]))
        metrics["train_seconds"] = time.perf_counter() - start
        for traj in test:
            beams, v = synthesize_beams(traj, cfg)
            v_hat, _ = estimator.predict(beams)
            rmse = velocity_rmse(v_hat, v)
            metrics["trajectories"][str(traj.number)] = {"velocity_rmse": rmse}
            metrics_path.write_text(json.dumps(metrics, indent=2))
            mlrun.log_metrics({f"traj{traj.number}/velocity_rmse_{k}": x for k, x in rmse.items()})
        mlrun.log_metrics({"train_seconds": metrics["train_seconds"]})
        mlrun.log_artifact(metrics_path)
        resolved = out_dir / "config_resolved.json"
        resolved.write_text(json.dumps(params, indent=2, default=str))
        mlrun.log_artifact(resolved)
    return metrics
