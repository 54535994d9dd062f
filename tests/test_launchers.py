"""Every experiment of conf/experiment composes on every launcher, and every subcommand answers --help (issue 32): no experiment holds a
launcher's own keys (joblib's n_jobs broke submitit's and SLURM's), each launcher's parallelism
lives in its preset (conf/hydra/launcher/local.yaml) or on the command line. One experiment runs
end to end through submitit_local in tests/test_tracking.py."""

import pytest
from hydra import compose, initialize_config_dir

from dvlprob.config.registry import CONF_DIR, register

EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))
LAUNCHERS = {"joblib": "JoblibLauncher", "submitit_local": "LocalLauncher", "slurm": "SlurmLauncher"}


@pytest.mark.parametrize("launcher", sorted(LAUNCHERS))
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_on_every_launcher(experiment, launcher):
    register()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"+experiment={experiment}", f"hydra/launcher={launcher}"],
                      return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith(LAUNCHERS[launcher])


def test_no_experiment_sets_a_launchers_key():
    for name in EXPERIMENTS:
        text = (CONF_DIR / "experiment" / f"{name}.yaml").read_text()
        assert "launcher:" not in text.replace("/hydra/launcher:", ""), name
    assert len(EXPERIMENTS) >= 7


def test_every_subcommand_answers_help():
    """``--help`` on each subcommand: its usage and options, exit 0 (issue 32: calibrate, check-data
    and labels passed it to Hydra as an override)."""
    from dvlprob.commands import COMMANDS
    from tests.conftest import run_app

    for name in [*COMMANDS, "report", "import-log"]:
        r = run_app(name, "--help")
        assert r.returncode == 0 and "usage" in r.stdout and name in r.stdout, (name, r.stderr)
        assert "--json" in r.stdout or name not in ("calibrate", "check-data", "labels")
