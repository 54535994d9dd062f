"""Estimators as plug-ins, and every option checked before any data is read.

A user's own estimator is a module outside ``dvlprob`` (here a tmp dir on ``sys.path``) and a YAML
in their own conf folder (``hydra.searchpath``): ``python -m dvlprob estimator=<name>`` runs it
end to end, with no edit to the package and no schema of its own."""

import json
import re
import textwrap
from functools import lru_cache

import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

from dvlprob import config
from dvlprob.config.registry import composed
from dvlprob.run.job import preflight

from tests.conftest import SMALL_SIM, run_app

TOY = '''
import numpy as np
import torch

from dvlprob.dvl import janus_matrix, least_squares
from dvlprob.estimators import Estimator


class ScaledLS(Estimator):
    """LS, its velocity times a gain: on noise-free beams its error is (gain - 1) v exactly."""

    title = "Scaled LS"

    def __init__(self, name, beam_pitch_deg, gain=1.0, r_std=0.02):
        self.name, self.gain, self.r_std = name, gain, r_std
        self.T = janus_matrix(beam_pitch_deg)

    def fit(self, beams, velocity, context=None):
        self.trained_on = len(beams)
        return self

    def predict(self, beams, context=None):
        v = self.gain * least_squares(beams, self.T).velocity
        return v, np.broadcast_to(self.r_std**2 * np.eye(3), (len(v), 3, 3)).copy()

    def state_dict(self):
        return {"gain": torch.tensor(self.gain)}

    def load_state_dict(self, state):
        self.gain = float(state["gain"])
'''


@pytest.fixture
def toy_conf(tmp_path, monkeypatch):
    """The user's package (``toy_estimator.py`` on ``sys.path``) and conf folder (``estimator/toy.yaml``)."""
    package, conf = tmp_path / "user", tmp_path / "user_conf"
    (conf / "estimator").mkdir(parents=True)
    package.mkdir()
    (package / "toy_estimator.py").write_text(TOY)
    (conf / "estimator" / "toy.yaml").write_text(textwrap.dedent("""\
        _target_: toy_estimator.ScaledLS
        name: toy
        gain: 1.02
        """))
    monkeypatch.syspath_prepend(str(package))
    return conf


def test_a_users_estimator_runs_end_to_end_from_its_own_package_and_conf(tmp_path, toy_conf, store, sim_root):
    from dvlprob import report
    from dvlprob.data import load_trajectory

    proc = run_app(*SMALL_SIM, f"hydra.searchpath=[file://{toy_conf}]", "estimator=toy", "dvl.bias=0.0",
                   "dvl.noise_std=0.0", f"hydra.run.dir={tmp_path}/run", f"tracking.uri={store}",
                   f"tracking.artifact_root={tmp_path}/artifacts", f"data.root={sim_root}", f"cache_dir={tmp_path}/cache",
                   "figures=false")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["estimator"] == "toy" and metrics["complete"]
    from dvlprob import config
    from dvlprob.config.registry import composed
    from dvlprob.datasets import resolve_root

    v = load_trajectory(resolve_root(config.load(composed([*SMALL_SIM, f"data.root={sim_root}"])).data), 3).dvl.v
    rmse = metrics["trajectories"]["3"]["velocity_rmse"]
    np.testing.assert_allclose([rmse[a] for a in "xyz"], 0.02 * np.sqrt(np.mean(v**2, 0)), rtol=1e-9)
    assert "ekf_rmse" in metrics["trajectories"]["3"] and (tmp_path / "cache").glob("toy-*.pt")
    assert report.label("toy", None, "white", target="toy_estimator.ScaledLS") == "Scaled LS"
    # its keys are checked by its own constructor, before any data: exit 2 naming the key
    bad = run_app(*SMALL_SIM, f"hydra.searchpath=[file://{toy_conf}]", "estimator=toy", "+estimator.offset=1",
                  f"data.root={tmp_path}/nowhere", "tracking=off")
    assert bad.returncode == 2 and "offset" in bad.stderr and not (tmp_path / "nowhere").exists()


#: One bad value of each conf group's options, and the key its error must name.
BAD_OPTIONS = [
    ("estimator=mogpr", "estimator.mean=median", "estimator.mean"),
    ("estimator=mogpr", "estimator.covariance=full", "estimator.covariance"),
    ("estimator=mogpr", "estimator.kernels=[rbf,linear]", "estimator.kernels"),
    ("estimator=mogpr", "estimator.inference=nystrom", "estimator.inference"),
    ("estimator=mogpr", "estimator.engine=jax", "estimator.engine"),
    ("estimator=mogpr", "estimator.noise=heavy", "estimator.noise"),
    ("estimator=mogpr", "estimator.trainer.lr=0", "estimator.trainer.lr"),
    ("estimator=mogpr_sensor", "estimator.linear_mean=quadratic", "estimator.linear_mean"),
    ("estimator=mogpr_sensor", "estimator.noise_model=depth", "estimator.noise_model"),
    ("estimator=mogpr_sensor", "estimator.term_selection=aic", "estimator.term_selection"),
    ("estimator=mogpr_sensor", "estimator.noise_level=spectral", "estimator.noise_level"),
    ("estimator=beamsnet", "estimator.version=v3", "estimator.version"),
    ("estimator=ls", "estimator.covariance=sandwich", "estimator.covariance"),
    ("estimator=ls_corrected", "estimator.correction=cubic", "estimator.correction"),
    ("estimator=ls", "estimator._target_=dvlprob.estimators.Nothing", "estimator._target_"),
    ("error_model=white", "error_model.name=pink", "error_model.name"),
    ("error_model=gauss_markov", "error_model.folds=5", "error_model.folds"),
    ("ekf=default", "ekf.update=sonar", "ekf.update"),
    ("ekf=default", "ekf.dvl_states=[scale_factor,heave]", "ekf.dvl_states"),
    ("ekf=default", "ekf.aiding=[gps]", "ekf.aiding"),
    ("ekf=default", "ekf.smoother=ukf", "ekf.smoother"),
    ("ekf=default", "ekf.gate_probability=1.5", "ekf.gate_probability"),
    ("ekf=default", "ekf.dvl_states=[beam_bias]", "ekf.dvl_states: beam_bias needs ekf.update=beams"),
    ("ekf=default", "ekf.p0_scale_factor=-0.01", "ekf.p0_scale_factor must be >= 0"),
    ("dvl=janus", "dvl.beam_scale=[0.01,0.01]", "dvl.beam_scale must have 4 values"),
    ("dvl=janus", "dvl.beam_scale=[-1,0,0,0]", "dvl.beam_scale: each beam's scale error must be > -1"),
    ("dvl=janus", "dvl.true_mounting_deg=[0,1]", "dvl.true_mounting_deg must have 3 values"),
    ("dvl=janus", "dvl.noise_speed_coeff=-0.01", "dvl.noise_speed_coeff must be >= 0"),
    ("dvl=janus", "dvl.true_time_offset_s=0.7", "dvl.true_time_offset_s"),
    ("data=sim", "data.labels.aiding=[gps]", "data.labels.aiding: unknown 'gps'"),
    ("data=sim", "data.labels.dvl_states=[heading]", "data.labels.dvl_states: unknown 'heading'"),
    ("data=sim", "data.dvl_time_offsets=radio", "data.dvl_time_offsets"),
    ("data=sim", "data.installation=guessed", "data.installation"),
    ("data=sim", "data.reference=usbl", "data.reference"),
    ("dvl=janus", "dvl.beam_pitch_deg=95", "dvl.beam_pitch_deg"),
    ("dvl=janus", "dvl.noise_std=-1", "dvl.noise_std"),
    ("dvl=janus", "dvl.missing_beam_prob=1.5", "dvl.missing_beam_prob"),
    ("dvl=janus", "dvl.dead_beams=[5]", "dvl.dead_beams"),
    ("dvl=janus", "dvl.outages=[[10,-1]]", "dvl.outages"),
    ("data=sim", "data.labels.source=oracle", "data.labels.source"),
    ("data=sim", "data.sim.manoeuvres=[loop]", "data.sim.manoeuvres"),
    ("data=sim", "data.test=[2]", "data.train and data.test"),
    ("data=sim", "data.imu_rate_hz=0", "data.imu_rate_hz"),
    ("data=sim", "data.truth=lidar", "data.truth"),
    ("tracking=mlflow", "tracking.heartbeat_s=0", "tracking.heartbeat_s"),
]


def composed_with(group: str, override: str):
    """The config of ``group`` and ``override`` as a job gets it, composed by Hydra (the base of
    each data and group once, ``base``), the override set on it (a bad value of a typed key raises
    there, as Hydra's own override would)."""
    k, _, v = override.partition("=")
    cfg = base("data=akit" if "true_time_offset" in override else "data=sim", group).copy()  # a simulator setting
    OmegaConf.update(cfg, k, yaml.safe_load(v))  # on recorded data
    return config.load(cfg)


@lru_cache
def base(data: str, group: str):
    return composed([data, "data.train=[1,2]", "error_model.folds=2", group])


@pytest.mark.parametrize("group,override,key", BAD_OPTIONS, ids=[o for _, o, _ in BAD_OPTIONS])
def test_each_bad_option_is_refused_naming_its_key_before_any_data_is_read(group, override, key):
    """What a job checks before it reads data (``preflight``), on each bad option."""
    with pytest.raises(ValueError, match=re.escape(key)):
        preflight(composed_with(group, override))


#: One bad option per conf group, through the app: exit 2, the key named, nothing simulated.
APP_CASES = [case for case in BAD_OPTIONS if case[1] in {
    "estimator.mean=median", "estimator._target_=dvlprob.estimators.Nothing", "error_model.name=pink",
    "ekf.update=sonar", "dvl.beam_scale=[0.01,0.01]", "data.dvl_time_offsets=radio", "data.test=[2]",
    "data.truth=lidar", "tracking.heartbeat_s=0"}]


@pytest.mark.parametrize("group,override,key", APP_CASES, ids=[o for _, o, _ in APP_CASES])
def test_a_bad_option_exits_2_naming_its_key_before_any_data_is_read(tmp_path, group, override, key):
    root = tmp_path / "sim"
    data = "data=akit" if "true_time_offset" in override else "data=sim"  # a simulator setting on recorded data
    proc = run_app(data, f"data.root={root}", "data.train=[1,2]", "error_model.folds=2", group, override,
                   "tracking=off", f"hydra.run.dir={tmp_path}/run", f"cache_dir={tmp_path}/cache")
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert key in proc.stderr, proc.stderr
    assert not root.exists()  # nothing was simulated, so nothing was read
