"""One job, the only orchestrator: data -> beams -> estimator -> EKF -> metrics -> metrics.json
and MLflow. It takes the config's lock, skips a config that already finished, computes into the
run folder (trained models and labels from the cache), and records the result."""

from __future__ import annotations

import json
import logging
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from dvlprob import labels, tracking
from dvlprob.beams import synthesize_beams
from dvlprob.build import JobParts, build_estimator, job_parts, run_name
from dvlprob.calibration import installation
from dvlprob.config import Config, check
from dvlprob.config.dvl import check_outages
from dvlprob.data import Trajectory
from dvlprob.datasets import load_split, resolve_missions, resolve_root, trajectory_spans
from dvlprob.data.context import Context
from dvlprob.estimators import Estimator, estimator_class
from dvlprob.estimators.gauss_markov import GaussMarkovR
from dvlprob.files import file_lock
from dvlprob.run import cache, outputs
from dvlprob.run.scores import corrected_dvl, navigate_mission, score_trajectory
from dvlprob.timings import Timings, phase

log = logging.getLogger(__name__)

#: A training set: per trajectory its beams (M, 4), labels (M, 3) and context.
Pairs = list[tuple[np.ndarray, np.ndarray, Context]]


def training_set(parts: JobParts, params: dict[str, Any], root: Path, train: list[Trajectory], data: str
                 ) -> tuple[Pairs, dict[str, Any] | None]:
    """The synthesised beams of ``train`` with their labels: the target velocity, or with
    ``data.truth=smoothed`` the smoother's labels (``dvlprob.labels``) on the trajectories that
    ``check-data`` passes, cached by what makes them (``data``: the training files' content). Returns
    the pairs, and for smoothed labels
    what they are: ``{rmse, mean, raw_ls, pings, trajectories, left_out}`` (``labels.label_quality``)."""
    source, how = parts.scoring.beams, parts.scoring.labels
    if not parts.smoothed_labels:
        return [synthesize_beams(t, source) for t in train], None
    used, left_out = labels.select(train, how)
    pairs = [synthesize_beams(t, source) for t in used]
    numbers = [t.key for t in used]
    velocity = cache.cached_labels(parts.cache_dir, cache.labels_key(params, root, numbers), numbers,
                                   lambda: [labels.label_velocity(t, b, how) for t, (b, _, _) in zip(used, pairs)], data)
    info = {**labels.label_quality(used, velocity, [b for b, _, _ in pairs], how),
            "trajectories": numbers, "left_out": {str(n): f for n, f in left_out.items()}}
    return [(b, v, c) for (b, _, c), v in zip(pairs, velocity)], info


def fit(estimator: Estimator, pairs: Pairs) -> float:
    """Train ``estimator`` on ``pairs`` less the pings without a label (NaN: the smoother's GT
    start); the training time [s]."""
    beams, v = np.concatenate([b for b, _, _ in pairs]), np.concatenate([v for _, v, _ in pairs])
    context = Context.concat([c for _, _, c in pairs])
    labelled = np.isfinite(v).all(1)
    if not labelled.all():
        beams, v, context = beams[labelled], v[labelled], context[labelled]
    start = time.perf_counter()
    estimator.fit(beams, v, context)
    return time.perf_counter() - start


def trained_estimator(parts: JobParts, params: dict[str, Any], root: Path, pairs: Pairs, estimator: Estimator,
                      data: str) -> tuple[Estimator, float]:
    """``estimator`` (``parts.new_estimator``) trained on ``pairs``, or loaded from the model cache
    (``cache.cached_model``; ``data``: the training files' content; a warm start from the nearest
    cached model of a sweep's other DVL errors, ``cache.WarmSpot``); and its training time (0 when cached)."""
    return cache.cached_model(parts.cache_dir, cache.model_key(params, root, estimator), estimator,
                              parts.new_estimator, lambda e: fit(e, pairs), data,
                              cache.WarmSpot.of(params, root, estimator))


@contextmanager
def job_lock(cache_dir: str | None, key: str) -> Iterator[None]:
    """One job per config at a time across processes and sweeps (an flock in ``cache_dir/locks``):
    a second sweep's job of the same config waits, then finds it FINISHED. No-op without a cache."""
    if not cache_dir:
        yield
        return
    with file_lock(Path(cache_dir) / "locks" / f"{key}.lock"):
        yield


def preflight(cfg: Config) -> type[Estimator]:
    """Every check of a job before any data is read, simulated or loaded (a ValueError naming the
    key): each group's options (``config.check``), the missions a log folder names
    (``datasets.resolve_missions``), the estimator's class and its own checks (built
    once, untrained), the trajectories there and the outages in them. Returns the estimator's class."""
    check(cfg)
    resolve_missions(cfg.data)
    cls = estimator_class(cfg.estimator["_target_"])
    build_estimator(cfg)
    check_outages(cfg.dvl.outages, trajectory_spans(cfg.data))
    return cls


def run(cfg: Config, out_dir: Path, params: dict[str, Any], parent_run_id: str | None = None,
        overrides: str | None = None) -> dict[str, Any] | None:
    """Run one configuration; ``params`` is the resolved config as a plain dict (for MLflow),
    ``overrides`` the job's overrides in a sweep (for the run's name). Every config value is
    checked first (``preflight``).

    Returns None without work when a FINISHED run of the same config is already tracked; a run
    left RUNNING by a killed job is marked KILLED first (``Tracker.finished``). With tracking on,
    a config whose run folder is complete from an earlier job (whose tracking failed) is logged
    from that folder, not computed again. Otherwise the job computes into ``out_dir``, rewriting
    ``metrics.json`` after every test trajectory so that a failure keeps what was done, and logs
    the folder. When the store does not answer the folder is still complete, and the job ends
    with the TrackingUnavailable that names the store.
    """
    cls = preflight(cfg)
    key = cache.result_key(params, cls.training_version)
    timings = Timings()
    with timings.active(), phase("load"):  # a simulated set is simulated on first use, and every file read
        data = cache.data_key(cfg.cache_dir, resolve_root(cfg.data), list(cfg.data.train) + list(cfg.data.test))
    tags = {"estimator": cfg.estimator["name"], "error_model": cfg.error_model.name, tracking.DATA_KEY_TAG: data,
            tracking.TITLE_TAG: cls.title or cfg.estimator["name"], tracking.BASELINE_TAG: str(cls.baseline)}
    name = run_name(cfg, overrides)
    with job_lock(cfg.cache_dir, key):
        tracker = tracking.Tracker(cfg.tracking)
        done = tracker.finished(key, data)
        folder = cache.completed_folder(cfg.cache_dir, key, data)
        if done:
            log.info("config %s already finished on the same data as MLflow run %s: skipped", key, done)
            if folder is not None:  # this run's folder holds its run too
                outputs.link_folder(folder, out_dir)
            return None
        folder = folder if cfg.tracking.enabled else None
        if folder is not None:
            log.info("config %s is complete in %s: logged from there, not computed again", key, folder)
            outputs.link_folder(folder, out_dir)
            with tracker.run(params, key, tags, parent_run_id, name) as mlrun:
                outputs.log_folder(mlrun, out_dir)
            tracker.raise_if_unavailable()
            return json.loads((out_dir / "metrics.json").read_text())
        out_dir.mkdir(parents=True, exist_ok=True)
        with tracker.run(params, key, tags, parent_run_id, name) as mlrun:
            try:
                metrics = compute(job_parts(cfg), out_dir, params, name, timings)
            finally:
                outputs.log_folder(mlrun, out_dir)  # what was done, also when the job fails
        cache.record_completed(cfg.cache_dir, key, out_dir, data)
    tracker.raise_if_unavailable()
    return metrics


def compute(parts: JobParts, out_dir: Path, params: dict[str, Any], description: str,
            timings: Timings | None = None) -> dict[str, Any]:
    """The job's work, into ``out_dir``: train (or load) the estimator, then per test
    trajectory its scores (``scores.score_trajectory``) and files, as metrics.json (``complete``
    once every trajectory is in), CSVs, PNGs, the model and the resolved config; its phases added
    to ``timings`` (those of ``run`` before it)."""
    estimator = parts.new_estimator()  # the estimator's own checks, before any data is loaded
    timings = timings if timings is not None else Timings()
    with timings.active():
        return timed_compute(parts, out_dir, params, description, estimator, timings)


def prepared_split(parts: JobParts) -> tuple[Path, list[Trajectory], list[Trajectory], installation.Installation, str]:
    """The data root, the train and test trajectories prepared by the installation fitted on them
    (``installation.fit``), that installation, and the key of the training files' content (what
    the model and labels are made of)."""
    with phase("load"):
        root = resolve_root(parts.data)
        log.info("data from %s", root)
        train, test = load_split(parts.data, root, parts.max_speed_mps, progress=parts.progress)
        data = cache.data_key(parts.cache_dir, root, list(parts.data.train))
    with phase("calibrate", absorb=True):
        mount = installation.fit(parts.installation, train, test)
        return root, mount.prepared(train), mount.prepared(test), mount, data


def timed_compute(parts: JobParts, out_dir: Path, params: dict[str, Any], description: str, estimator: Estimator,
                  timings: Timings) -> dict[str, Any]:
    """``compute`` with every phase timed (``dvlprob.timings``), metrics.json's ``timings``."""
    root, train, test, mount, data = prepared_split(parts)
    (out_dir / "config_resolved.json").write_text(json.dumps(params, indent=2, default=str))
    with phase("labels", absorb=True):
        pairs, label_info = training_set(parts, params, root, train, data)
    with phase("train"):
        estimator, seconds = trained_estimator(parts, params, root, pairs, estimator, data)
    metrics: dict[str, Any] = {"estimator": estimator.name, "description": description, "train_seconds": seconds,
                               "model": estimator.describe(), "training": estimator.training,
                               "installation": mount.as_json(),
                               "dvl_time_offset": {str(n): o.as_json() for n, o in mount.offsets.items()},
                               "trajectories": {}}
    if label_info is not None:
        metrics["labels"] = label_info
    with phase("calibrate"):
        correction = corrected_dvl(train, parts.scoring) if parts.scoring.reference_gt else None
    if correction is not None:
        metrics["corrected_dvl"] = correction.as_json()
    if isinstance(estimator, GaussMarkovR):  # the identified error model, beside what it did
        gm = estimator.model
        metrics["gauss_markov"] = {k: dict(zip("xyz", map(float, getattr(gm, k))))
                                   for k in ("phi", "tau", "sigma", "inflation")}
    with phase("outputs"):
        estimator.save(out_dir / "model.pt")
    for traj in test:
        scored = (score_trajectory(traj, estimator, parts.scoring, correction) if traj.gt is not None
                  else navigate_mission(traj, estimator, parts.scoring))
        with phase("outputs"):
            outputs.write_trajectory(out_dir, traj, scored, parts.figures, estimator.name)
            metrics["trajectories"][traj.label] = scored.result
            outputs.write_metrics(out_dir, metrics)
    metrics["timings"] = timings.as_json()
    log.info("timings [s]: %s", timings.line())
    metrics["complete"] = True
    outputs.write_metrics(out_dir, metrics)
    return metrics
