"""Hydra entry point: ``dvlprob ...`` or ``python -m dvlprob ...`` with Hydra overrides; ``dvlprob
report``, ``calibrate``, ``check-data`` and ``labels`` are commands (``dvlprob.commands``)."""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from dvlprob import config
from dvlprob.config.registry import CONF_DIR, register
from dvlprob.core import DataError

log = logging.getLogger("dvlprob")
#: Exit status for bad input (data or config values): distinct from Hydra's 1 for a crash.
EXIT_BAD_INPUT = 2
#: Exit status when the tracking store did not answer (the job's run folder is complete).
EXIT_TRACKING = 3
#: Exit status on Ctrl-C: 128 + SIGINT, as a shell reports a process that SIGINT ended.
EXIT_INTERRUPTED = 130

register()
#: Whether this process entered a job: Hydra exits with status 1 both for its own config errors
#: (before any job) and for a job that crashed; ``main`` tells them apart by this.
JOB_STARTED = []


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def job(cfg: DictConfig) -> None:
    """One configuration. In a multirun a failing job is logged (its MLflow run is FAILED)
    and the sweep goes on; a single run exits with status 2 on bad input."""
    JOB_STARTED.append(True)
    typed = config.load(cfg)  # dataclass instances; schema errors surface before work
    hc = HydraConfig.get()
    multirun = hc.mode == RunMode.MULTIRUN
    if not multirun:  # a sweep's job checks inside its tracked run, which is then FAILED
        try:
            config.check(typed)
        except ValueError as e:
            log.error("%s", e)
            sys.exit(EXIT_BAD_INPUT)
    # torch, mlflow and matplotlib take 3.5 s to import: only once the config is valid, so that a
    # typo, --help and --cfg answer at once
    from dvlprob import sweep, tracking
    from dvlprob.run import job as run_job, outputs

    if os.environ.get("CI"):
        typed.progress = False
    out_dir = Path(hc.runtime.output_dir)
    parent = Path(hc.sweep.dir) / sweep.PARENT_RUN_FILE if multirun else None
    try:
        metrics = run_job.run(typed, out_dir, OmegaConf.to_container(cfg, resolve=True),
                              parent.read_text() if parent is not None and parent.is_file() else None,
                              sweep_label(hc) if multirun else None)
    except Exception as e:
        if multirun:  # the sweep goes on, and ends naming it (sweep.SweepCallback)
            log.exception("job %s failed: %s", hc.job.num, e)
            sweep.record_failure(Path(hc.sweep.dir), hc.job.num, sweep_label(hc) or "", e)
            return
        if isinstance(e, tracking.TrackingUnavailable):
            log.error("%s; the run folder %s is complete, and a rerun with the store back logs it", e, out_dir)
            sys.exit(EXIT_TRACKING)
        if isinstance(e, (DataError, ValueError)):
            log.error("%s", e)
            sys.exit(EXIT_BAD_INPUT)
        raise
    if metrics is None:
        print("already finished (MLflow), skipped" + (f"; metrics: {out_dir / 'metrics.json'}"
                                                      if (out_dir / "metrics.json").is_file() else ""))
        return
    print(outputs.rmse_table(metrics))
    print(f"metrics: {out_dir / 'metrics.json'}")


def sweep_label(hc) -> str | None:
    """This job's values of the keys its sweep varies (written by ``sweep.SweepCallback``), or
    all its overrides when the sweep did not record them."""
    from dvlprob import sweep

    path = Path(hc.sweep.dir) / sweep.SWEEP_KEYS_FILE
    if not path.is_file():
        return hc.job.override_dirname
    return sweep.job_label(json.loads(path.read_text()), list(hc.overrides.task))


def is_command(word: str) -> bool:
    """Whether a first argument may name a command: a bare word, not a Hydra override (``key=value``,
    ``+key``, ``~key``) or option (``-m``, ``--cfg``)."""
    return "=" not in word and not word.startswith(("-", "+", "~"))


def run_command(name: str, args: list[str]) -> None:
    """Run command ``name`` of ``dvlprob.commands`` and exit with its status (2 on bad input);
    return when there is no such command (Hydra then says what is wrong with the word)."""
    from dvlprob import commands  # scipy.optimize (1.3 s): only for a command, not for a job

    if name not in commands.COMMANDS:
        return
    if {"--help", "-h"} & set(args):
        print(commands.usage(name))
        sys.exit(0)
    try:
        sys.exit(commands.COMMANDS[name](args))
    except (DataError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def main() -> None:
    """``dvlprob report [...]`` writes the sweep report, ``dvlprob calibrate``, ``dvlprob check-data``
    and ``dvlprob labels`` take Hydra overrides, ``dvlprob import-log`` its own options (no
    config: ``dvlprob.data.importlog``); anything else is a Hydra job."""
    if len(sys.argv) > 1 and sys.argv[1] == "report":
        from dvlprob import report

        sys.exit(report.main(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] == "import-log":  # no config, no Hydra: bags in, a mission out
        from dvlprob.data import importlog

        sys.exit(importlog.main(sys.argv[2:]))
    if len(sys.argv) > 1 and is_command(sys.argv[1]):
        try:
            run_command(sys.argv[1], sys.argv[2:])
        except KeyboardInterrupt:  # a command keeps what it wrote (replay: its solution so far)
            print(f"interrupted: {sys.argv[1]} stopped; what it wrote is kept", file=sys.stderr)
            sys.exit(EXIT_INTERRUPTED)
    JOB_STARTED.clear()
    try:
        job()
    except KeyboardInterrupt:  # what was solved is on disk (metrics.json per trajectory); the run is KILLED
        print("interrupted: what was solved is kept in the run folder", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    except SystemExit as e:
        if e.code == 1 and not JOB_STARTED:  # Hydra's own error in the config or the overrides: bad input
            sys.exit(EXIT_BAD_INPUT)
        raise
