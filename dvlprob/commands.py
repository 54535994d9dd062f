"""The app's commands besides a job, each taking Hydra overrides of the same config tree:

    dvlprob calibrate [overrides]    the DVL installation from the training trajectories with GT
    dvlprob check-data [overrides]   the consistency checks of every train and test trajectory
    dvlprob labels [overrides]       the self-supervised labels' quality before training on them
"""

from __future__ import annotations

from typing import Callable

from dvlprob import calibrate, checks, config
from dvlprob.config import Config
from dvlprob.config.store import composed
from dvlprob.data import load_trajectory, resolve_root


def compose_config(overrides: list[str]) -> Config:
    """The typed config of ``conf/`` with Hydra overrides, outside a Hydra job, checked."""
    cfg = config.load(composed(overrides))
    config.check(cfg)
    return cfg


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
    lever = checks.check_lever_arm(cfg.dvl.lever_arm_m, [trajs[n] for n in cfg.data.train])
    print(f"lever arm used [m]: {' '.join(f'{x:.3f}' for x in lever)}")
    print(checks.check_table({n: checks.check_trajectory(t, lever) for n, t in trajs.items()}))
    return 0


def labels_command(overrides: list[str]) -> int:
    """``dvlprob labels [overrides]``: the self-supervised labels of ``data.truth=smoothed`` on the
    training trajectories (``data.labels``), and their error against GT beside raw LS's, per
    trajectory and pooled: what the labels are worth before a model is trained on them."""
    from dvlprob import labels
    from dvlprob.beams import synthesize_beams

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


COMMANDS: dict[str, Callable[[list[str]], int]] = {"calibrate": calibrate_command, "check-data": check_data_command,
                                                   "labels": labels_command}
