"""The app's commands besides a job, each taking Hydra overrides of the same config tree:

    dvlprob calibrate [overrides] [--json FILE]    the DVL installation and clock offsets from the
                                                   training trajectories with GT
    dvlprob check-data [overrides] [--json FILE] [--warn-only]
                                                   the consistency checks of every train and test
                                                   trajectory; exit 4 when one is flagged
    dvlprob labels [overrides] [--json FILE]       the self-supervised labels' quality before
                                                   training on them
    dvlprob export-log [overrides] --out DIR       the train and test trajectories of A-KIT or
                                                   the simulator as a log folder (data=log)

``dvlprob import-log BAG ...`` (one ROS bag as one mission of a log folder) takes no config: the
app runs ``dvlprob.data.importlog`` for it.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
from omegaconf import DictConfig, OmegaConf

from dvlprob import build, config
from dvlprob.calibration import acceptance, calibrate, checks, installation, motion
from dvlprob.config import Config
from dvlprob.config.registry import composed
from dvlprob.data import load_trajectory
from dvlprob.datasets import resolve_missions, resolve_root, trajectory_spans
from dvlprob.data.trajectory import label_order


#: Exit status of ``check-data`` when it flags a trajectory (bad input is 2, a tracking store down 3).
EXIT_FLAGGED = 4


def options(args: list[str], flags: tuple[str, ...] = (), values: tuple[str, ...] = ("--json",)
            ) -> tuple[list[str], dict[str, Any]]:
    """The Hydra overrides of a command's arguments, and its own options: ``flags`` (True when
    given) and ``values`` (the argument after them)."""
    overrides, found, rest = [], {f: False for f in flags} | {v: None for v in values}, list(args)
    while rest:
        arg = rest.pop(0)
        if arg in flags:
            found[arg] = True
        elif arg in values:
            if not rest:
                raise ValueError(f"{arg} needs a value")
            found[arg] = rest.pop(0)
        else:
            overrides.append(arg)
    return overrides, found


def usage(name: str) -> str:
    """A command's ``--help``: its docstring, and where its Hydra overrides come from."""
    doc = " ".join((COMMANDS[name].__doc__ or "").split())
    return (f"usage: python -m dvlprob {name} [OVERRIDES] [OPTIONS]\n\n{doc}\n\n"
            "OVERRIDES are Hydra overrides of the config tree in conf/ (e.g. data=akit \"data.train=[1,2]\"): every key "
            "is in docs/configuration.md, and `python -m dvlprob --help` lists the groups.")


def write_json(path: str | None, tree: dict[str, Any]) -> None:
    """A command's results as JSON in ``path`` (when given)."""
    if path:
        Path(path).write_text(json.dumps(tree, indent=2))


def load(cfg: Config, numbers: list[int]) -> list:
    """The trajectories ``numbers`` of the config's data root (each there, or a DataError naming
    the key that asks for it)."""
    trajectory_spans(cfg.data)
    root = resolve_root(cfg.data)
    return [load_trajectory(root, n, cfg.data.imu_rate_hz, cfg.data.dvl_rate_hz, cfg.dvl.max_speed_mps) for n in numbers]


def compose_config(overrides: list[str], test_set: bool = True) -> Config:
    """The typed config of ``conf/`` with Hydra overrides, outside a Hydra job, checked; without
    ``test_set``, ``data.test`` emptied and not checked (a command that does not use it)."""
    return checked_config(composed(overrides), test_set)


def checked_config(node: DictConfig, test_set: bool = True) -> Config:
    """``compose_config`` of a composed config ``node``."""
    cfg = config.load(node)
    if not test_set:
        cfg.data.test = []
    config.check(cfg, test_set)
    resolve_missions(cfg.data)
    return cfg


def calibrate_command(args: list[str]) -> int:
    """``dvlprob calibrate [overrides] [--json FILE] [--fix-time-offsets]``: scale factor, mounting,
    lever arm and each trajectory's DVL clock offset from the trajectories of ``data.train`` with
    GT (its velocity on its track with ``data.gt_velocity=track``; ``data.test`` is not used, so not
    checked), with standard errors, the epochs rejected as outliers, a warning for a lever arm the
    data's motion does not support (``checks.lever_arm_warnings``), and the statistics of the
    EKF's motion constraint. The clock offsets are always fitted (``data.dvl_time_offsets`` says what a
    run applies, not what calibrate may see); ``--fix-time-offsets`` holds them at 0."""
    overrides, opts = options(args, flags=("--fix-time-offsets",))
    cfg = compose_config(overrides, test_set=False)
    trajs = load(cfg, list(cfg.data.train))
    track = installation.track_factors(cfg.data.gt_velocity == "track", trajs)  # against GT as a run uses it
    trajs = [installation.on_track(t, track) for t in trajs]
    cal = calibrate.cached_calibration(cfg.cache_dir, trajs, not opts["--fix-time-offsets"])
    std, tau = motion.motion_statistics(trajs)
    names = [t.key for t in trajs]  # the missions' names, never a log's import numbers
    print(f"DVL installation from trajectories {names} of {resolve_root(cfg.data)} "
          f"(eq. (1) of dvlprob.calibration.calibrate):")
    print(cal.table())
    tests = acceptance.installation_tests(cfg.cache_dir, trajs, cal, names,
                                                 not opts["--fix-time-offsets"])
    print(acceptance.table(tests))
    warnings = checks.lever_arm_warnings(cal)
    warnings += [f"trajectory {n}'s own data reject the common lever arm (p = {r['p_value']:.2g})"
                 for n, r in tests.items() if r["rejects_common"]]
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"motion constraint (GT body velocity y, z): ekf.constraint_std_mps=[{std[0]:.3f},{std[1]:.3f}] "
          f"ekf.constraint_time_s=[{tau[0]:.1f},{tau[1]:.1f}]")
    write_json(opts["--json"], {**cal.as_json(), "trajectories": names, "warnings": warnings,
                                "installation_test": {str(n): r for n, r in tests.items()},
                                "motion_constraint": {"constraint_std_mps": std.tolist(), "constraint_time_s": tau.tolist()}})
    return 0


def check_data_command(args: list[str]) -> int:
    """``dvlprob check-data [overrides] [--json FILE] [--warn-only]``: the consistency checks of
    every train and test trajectory, with the DVL at its measurement times (the clock offsets of
    ``data.dvl_time_offsets``) and the lever arm of ``data.installation`` (a zero configured one
    is calibrated on the training trajectories, so that a DVL mounted off the IMU is not flagged
    for the rotation its lever arm adds in turns). Exit ``EXIT_FLAGGED`` when a trajectory is
    flagged, unless ``--warn-only``."""
    overrides, opts = options(args, flags=("--warn-only",))
    cfg = compose_config(overrides)
    train = load(cfg, list(cfg.data.train))
    test = load(cfg, [n for n in cfg.data.test if n not in cfg.data.train])
    T = build.dvl_beam_matrix(cfg.dvl)
    results: dict[str, dict] = {t.label: {"dvl": checks.dvl_check(t, T), "flags": []} for t in train + test}
    complete = lambda ts: [t for t in ts if t.gt is not None and t.imu is not None]  # noqa: E731  GT's checks need both
    lever, mount = np.zeros(3), None
    print("the DVL by itself (its velocity and beams, no GT or IMU; dvlprob.dvl_report):")
    print(checks.dvl_table({n: r["dvl"] for n, r in results.items()}))
    if complete(train):
        mount = installation.fit(build.installation_fit(cfg), complete(train), complete(test))
        trajs = {t.key: t for t in mount.prepared(complete(train + test))}
        lever = build.checks_lever_arm(cfg).of([trajs[t.key] for t in complete(train)])
        for n, t in trajs.items():
            results[t.label] |= checks.check_trajectory(t, lever)
            if n in mount.tests:  # data.installation=calibrated: each trajectory's test of it
                results[t.label]["installation_test"] = mount.tests[n]
        print(f"DVL lever arm used [m]: {' '.join(f'{x:.3f}' for x in lever)}; GT's point from the IMU [m]: "
              f"{' '.join(f'{x:.3f}' for x in mount.gt_lever_arm)} ({mount.source}); DVL clock offsets: "
              f"{cfg.data.dvl_time_offsets}")
        print(checks.check_table({n: r for n, r in results.items() if "dvl_gt_rms_raw" in r}))
    if mount is not None and mount.tests:
        print("each trajectory's own lever arm against the common one (dvlprob.calibration.acceptance):")
        print(acceptance.table(mount.tests))
    write_json(opts["--json"], checks.check_json(results, np.asarray(lever)))
    flagged = sorted((n for n, r in results.items() if r["flags"]), key=label_order)
    if flagged and not opts["--warn-only"]:
        print(f"error: check-data flags trajectories [{', '.join(flagged)}] (--warn-only to exit 0)", file=sys.stderr)
        return EXIT_FLAGGED
    return 0


def labels_command(args: list[str]) -> int:
    """``dvlprob labels [overrides] [--json FILE]``: the self-supervised labels of
    ``data.truth=smoothed`` on the training trajectories (``data.labels``; with the run's DVL
    installation and clock offsets), and their error against GT at the DVL beside raw LS's, per
    trajectory and pooled: what the labels are worth before a model is trained on them. The JSON:
    ``{"trajectories": {traj: {rmse, mean, raw_ls, pings}}, "all": {...}, "left_out": {...}}``."""
    overrides, opts = options(args)
    from dvlprob import labels
    from dvlprob.beams import synthesize_beams

    cfg = compose_config(overrides)
    root = resolve_root(cfg.data)
    train = load(cfg, list(cfg.data.train))
    mount = installation.fit(build.installation_fit(cfg), train, [])
    train = mount.prepared(train)
    how, source = build.labeller(cfg), build.beam_source(cfg)
    used, left_out = labels.select(train, how)
    beams = [synthesize_beams(t, source)[0] for t in used]
    velocity = [labels.label_velocity(t, b, how) for t, b in zip(used, beams)]
    print(f"labels ({cfg.data.labels.source}) of trajectories {[t.key for t in used]} of {root}: "
          f"aiding {list(cfg.data.labels.aiding)}, "
          f"DVL states {list(cfg.data.labels.dvl_states)}; left out {sorted(left_out, key=label_order)}")
    per = {t.key: labels.label_quality([t], [v], [b], how) for t, v, b in zip(used, velocity, beams)}
    pooled = labels.label_quality(used, velocity, beams, how)
    print(labels.quality_table(per | {"all": pooled}))
    write_json(opts["--json"], {"trajectories": {str(n): q for n, q in per.items()}, "all": pooled,
                                "left_out": {str(n): f for n, f in left_out.items()},
                                "dvl_time_offset": {str(n): o.as_json() for n, o in mount.offsets.items()}})
    return 0


def export_log_command(args: list[str]) -> int:
    """``dvlprob export-log [overrides] --out DIR``: the trajectories of ``data.train`` and
    ``data.test`` as missions of the log folder DIR (``dvlprob.data.logfolder``), each named by
    its number (A-KIT's and the simulator's numbers are their names) and keeping it, with the beams that ``data.beams=synthesized``
    makes from this config as the recorded beams (eq. (eqn:7) on the DVL velocity; exact ones with
    ``dvl.bias=0 dvl.noise_std=0``) at the configured geometry. A-KIT and the simulator have no
    absolute time: their missions start at 0 ns; a log's keep their start and ENU origin."""
    from dvlprob.beams import synthesize_beams
    from dvlprob.data import logfolder as vehicle_log

    overrides, opts = options(args, values=("--out",))
    if not opts["--out"]:
        raise ValueError("export-log needs --out DIR (the log folder to write)")
    cfg = compose_config(overrides)
    numbers = list(dict.fromkeys(list(cfg.data.train) + list(cfg.data.test)))
    trajs = load(cfg, numbers)
    source = build.beam_source(cfg)
    out = Path(opts["--out"])
    vehicle_log.write_vehicle(out, vehicle_log.Vehicle(
        beam_unit_vectors=build.dvl_beam_matrix(cfg.dvl).tolist(),
        lever_arm_m=list(cfg.dvl.lever_arm_m), mounting_deg=list(cfg.dvl.mounting_deg)))
    for traj in trajs:
        recorded = dataclasses.replace(traj.dvl, beams=synthesize_beams(traj, source)[0])
        name = traj.label
        o = traj.recording.origin
        vehicle_log.write_mission(out, name, dataclasses.replace(traj, dvl=recorded), traj.recording.start_ns,
                                  f"dvlprob export-log {' '.join(overrides)}",
                                  rates={"imu": cfg.data.imu_rate_hz, "dvl": cfg.data.dvl_rate_hz},
                                  origin=None if o is None else dict(zip(("lat_deg", "lon_deg", "alt_m"), o)))
        print(f"{out / vehicle_log.MISSIONS / name}: trajectory {traj.label} of {resolve_root(cfg.data)}")
    return 0


def replay_command(args: list[str]) -> int:
    """Stream each test mission's tables (data.test) through the navigator in stamp order, as a
    vehicle would, with the estimator trained as a run trains it and called per ping: the solution
    appended to DIR/replay_<name>.csv as it goes (--out DIR, default runs/replay), its track as
    GeoJSON, a summary with the per-ping latency. --speed N paces it to N x real time, --bag OUT also
    writes a ROS 2 MCAP bag (nav_msgs/Odometry, sensor_msgs/NavSatFix). nav.max_delay_s=S puts
    samples late by up to S seconds back in order; with ekf.smoother=rts, nav.smoother_lag_s=L
    smooths with a lag of L seconds (DIR/replay_<name>_smoothed.csv). Ctrl-C keeps what was solved
    and exits 130."""
    from dvlprob.run import replay  # torch and the estimators: only for this command

    overrides, opts = options(args, values=("--speed", "--out", "--bag"))
    node = composed(overrides)
    cfg, params = checked_config(node), OmegaConf.to_container(node, resolve=True)  # params: the run's model key
    out = Path(opts["--out"] or "runs/replay")
    out.mkdir(parents=True, exist_ok=True)
    parts = build.job_parts(cfg)
    estimator, test = replay.trained(parts, params)
    for traj in test:
        bag = None
        if opts["--bag"]:  # one bag folder per mission under OUT when there are several
            bag = Path(opts["--bag"]) / traj.label if len(test) > 1 else Path(opts["--bag"])
        summary = replay.replay(traj, estimator, parts, out, float(opts["--speed"]) if opts["--speed"] else None, bag)
        print(replay.summary_line(summary), flush=True)
    return 0


COMMANDS: dict[str, Callable[[list[str]], int]] = {"calibrate": calibrate_command, "check-data": check_data_command,
                                                   "labels": labels_command, "export-log": export_log_command,
                                                   "replay": replay_command}
