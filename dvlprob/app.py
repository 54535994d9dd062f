"""Hydra entry point: ``dvlprob ...`` or ``python -m dvlprob ...`` with Hydra overrides."""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path

import hydra
import numpy as np
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from dvlprob import calibrate
from dvlprob.config import Config, register_configs, validate
from dvlprob.data import DataError, load_trajectory, resolve_root

log = logging.getLogger("dvlprob")
CONF_DIR = str(Path(__file__).resolve().parent.parent / "conf")
#: Exit status for bad input (data or config values): distinct from Hydra's 1 for a crash.
EXIT_BAD_INPUT = 2
#: Exit status when the tracking store did not answer (the job's run folder is complete).
EXIT_TRACKING = 3

register_configs()


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def job(cfg: DictConfig) -> None:
    """One configuration. In a multirun a failing job is logged (its MLflow run is FAILED)
    and the sweep goes on; a single run exits with status 2 on bad input."""
    typed = OmegaConf.to_object(cfg)  # dataclass instances; schema errors surface before work
    hc = HydraConfig.get()
    multirun = hc.mode == RunMode.MULTIRUN
    if not multirun:  # a sweep's job checks inside its tracked run, which is then FAILED
        try:
            validate(typed)
        except ValueError as e:
            log.error("%s", e)
            sys.exit(EXIT_BAD_INPUT)
    # torch, mlflow and matplotlib take 3.5 s to import: only once the config is valid, so that a
    # typo, --help and --cfg answer at once
    from dvlprob import experiment, tracking

    if os.environ.get("CI"):
        typed.progress = False
    out_dir = Path(hc.runtime.output_dir)
    parent = Path(hc.sweep.dir) / tracking.PARENT_RUN_FILE if multirun else None
    try:
        metrics = experiment.run(typed, out_dir, OmegaConf.to_container(cfg, resolve=True),
                                 parent.read_text() if parent is not None and parent.is_file() else None,
                                 sweep_label(hc) if multirun else None)
    except Exception as e:
        if multirun:
            log.exception("job %s failed: %s", hc.job.num, e)
            return
        if isinstance(e, tracking.TrackingUnavailable):
            log.error("%s; the run folder %s is complete, and a rerun with the store back logs it", e, out_dir)
            sys.exit(EXIT_TRACKING)
        if isinstance(e, (DataError, ValueError)):
            log.error("%s", e)
            sys.exit(EXIT_BAD_INPUT)
        raise
    if metrics is None:
        print("already finished (MLflow), skipped")
        return
    print(experiment.rmse_table(metrics))
    print(f"metrics: {out_dir / 'metrics.json'}")


def sweep_label(hc) -> str | None:
    """This job's values of the keys its sweep varies (written by ``tracking.SweepCallback``),
    or all its overrides when the sweep did not record them."""
    from dvlprob import tracking

    path = Path(hc.sweep.dir) / tracking.SWEEP_KEYS_FILE
    if not path.is_file():
        return hc.job.override_dirname
    return tracking.job_label(json.loads(path.read_text()), list(hc.overrides.task))


def compose_config(overrides: list[str]) -> Config:
    """The typed config of ``conf/`` with Hydra overrides, outside a Hydra job."""
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return OmegaConf.to_object(compose(config_name="config", overrides=overrides))


def calibrate_command(overrides: list[str]) -> int:
    """``dvlprob calibrate [overrides]``: lever arm, mounting and scale factor of the DVL from
    the training trajectories (``data.train``) with GT, with standard errors, and the
    statistics of the EKF's motion constraint."""
    cfg = compose_config(overrides)
    root = resolve_root(cfg.data)
    trajs = [load_trajectory(root, n, cfg.data.imu_rate_hz, cfg.data.dvl_rate_hz) for n in cfg.data.train]
    print(f"DVL installation from trajectories {list(cfg.data.train)} of {root} (eq. (1) of dvlprob.calibrate):")
    print(calibrate.calibrate(trajs).table())
    std, tau = calibrate.motion_statistics(trajs)
    print(f"motion constraint (GT body velocity y, z): ekf.constraint_std_mps=[{std[0]:.3f},{std[1]:.3f}] "
          f"ekf.constraint_time_s=[{tau[0]:.1f},{tau[1]:.1f}]")
    return 0


def check_data_command(overrides: list[str]) -> int:
    """``dvlprob check-data [overrides]``: the consistency checks of every train and test
    trajectory; the lever arm is ``dvl.lever_arm_m`` when set, else calibrated on the training ones."""
    cfg = compose_config(overrides)
    root = resolve_root(cfg.data)
    trajs = {n: load_trajectory(root, n, cfg.data.imu_rate_hz, cfg.data.dvl_rate_hz)
             for n in list(cfg.data.train) + list(cfg.data.test)}
    lever = calibrate.check_lever_arm(cfg.dvl.lever_arm_m, [trajs[n] for n in cfg.data.train])
    print(f"lever arm used [m]: {' '.join(f'{x:.3f}' for x in lever)}")
    print(calibrate.check_table({n: calibrate.check(t, lever) for n, t in trajs.items()}))
    return 0


def labels_command(overrides: list[str]) -> int:
    """``dvlprob labels [overrides]``: the self-supervised labels of ``data.truth=smoothed`` on the
    training trajectories (``data.labels``), and their error against GT beside raw LS's, per
    trajectory and pooled: what the labels are worth before a model is trained on them."""
    from dvlprob import labels
    from dvlprob.experiment import synthesize_beams

    cfg = compose_config(overrides)
    root = resolve_root(cfg.data)
    train = [load_trajectory(root, n, cfg.data.imu_rate_hz, cfg.data.dvl_rate_hz) for n in cfg.data.train]
    used, left_out = labels.select(train, cfg)
    beams = [synthesize_beams(t, cfg)[0] for t in used]
    velocity = [labels.label_velocity(t, b, cfg) for t, b in zip(used, beams)]
    print(f"labels ({cfg.data.labels.source}) of trajectories {[t.number for t in used]} of {root}: "
          f"aiding {list(cfg.data.labels.aiding)}, "
          f"DVL states {list(cfg.data.labels.dvl_states)}; left out {sorted(left_out)}")
    print(labels.quality_table({t.number: labels.label_quality([t], [v], [b], cfg) for t, v, b in zip(used, velocity, beams)}
                               | {"all": labels.label_quality(used, velocity, beams, cfg)}))
    return 0


COMMANDS = {"calibrate": calibrate_command, "check-data": check_data_command, "labels": labels_command}


def main() -> None:
    """``dvlprob report [...]`` writes the sweep report, ``dvlprob calibrate``, ``dvlprob check-data``
    and ``dvlprob labels`` take Hydra overrides; anything else is a Hydra job."""
    if len(sys.argv) > 1 and sys.argv[1] == "report":
        from dvlprob import report

        sys.exit(report.main(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] in COMMANDS:
        try:
            sys.exit(COMMANDS[sys.argv[1]](sys.argv[2:]))
        except (DataError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            sys.exit(EXIT_BAD_INPUT)
    job()
