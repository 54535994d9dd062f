"""A change indicator for results (issue 43), as PX4's CI diffs EKF2's replayed outputs: the
headline metrics of docs/results.md's tables, pinned to the values recorded there. A change to the
filter, the labels or a fit that moves one fails here until the table is re-run from its command
and the pin moved in the same commit.

Pinned, on A-KIT's test trajectories 12 and 13: the per-ping velocity RMSE (norm), the EKF's v_N
and v_E RMSE and its position RMSE of
- the real_dvl experiment's four estimators (``ls_honest``, ``ls_calibrated``, ``mogpr_sensor_gt``,
  ``mogpr_sensor_smoothed``) and the perfect-model bound (``ls_honest data.truth=gt``): the table
  "The real DVL's own error, judged against GT";
- the paper sweep's LS and MOGPR at the paper's bias 0.011 m/s: LS as in "The paper sweep", MOGPR
  on every 8th training ping (n = 550; the sweep's n = 4400 fit takes 325 s cold, beyond this
  tier's budget): the same setup, the same code path.

``TOLERANCE``: 1% relative. A run reproduces its metrics to ~1e-9 on one machine; the tolerance
leaves room for another BLAS build, while a move like the one that made this test (the smoothed
labels' v_E, +33%) fails it by far.
"""

import json

import pytest

from tests.conftest import run_app

TOLERANCE = 0.01
REAL_DVL = ["+experiment=real_dvl", "hydra.mode=RUN"]
PAPER = ["+experiment=paper", "hydra.mode=RUN", "dvl.bias=0.011"]
#: run: (overrides, {trajectory: (v RMSE norm, EKF v_N, EKF v_E [m/s], EKF position RMSE [m])}),
#: measured 2026-12-22 at the commits of docs/results.md's tables.
REFERENCE = {
    "real_dvl/ls_honest": (REAL_DVL + ["estimator=ls_honest"],
                           {"12": (0.05924, 0.01877, 0.0091, 3.719), "13": (0.0622, 0.01504, 0.01016, 1.956)}),
    "real_dvl/ls_calibrated": (REAL_DVL + ["estimator=ls_calibrated"],
                               {"12": (0.05846, 0.01584, 0.0086, 2.126), "13": (0.0631, 0.01557, 0.00929, 2.854)}),
    "real_dvl/mogpr_sensor_gt": (REAL_DVL + ["estimator=mogpr_sensor_gt"],
                                 {"12": (0.05849, 0.01548, 0.00862, 2.036), "13": (0.06323, 0.01545, 0.00936, 2.844)}),
    "real_dvl/mogpr_sensor_smoothed": (REAL_DVL + ["estimator=mogpr_sensor_smoothed"],
                                       {"12": (0.05933, 0.0174, 0.01324, 1.783), "13": (0.06546, 0.01682, 0.01309, 3.385)}),
    "real_dvl/perfect_model": (REAL_DVL + ["estimator=ls_honest", "data.truth=gt"],
                               {"12": (0.05806, 0.01439, 0.00849, 1.832), "13": (0.05995, 0.02014, 0.0144, 2.066)}),
    "paper/ls": (PAPER + ["estimator=ls"],
                 {"12": (0.0591, 0.01718, 0.01933, 2.88), "13": (0.06122, 0.01519, 0.01582, 2.229)}),
    "paper/mogpr_n550": (PAPER + ["estimator=mogpr", "estimator.subsample=8"],
                         {"12": (0.05323, 0.02487, 0.0106, 6.181), "13": (0.05425, 0.02164, 0.01115, 3.593)}),
}


@pytest.fixture(scope="session")
def shared_cache(tmp_path_factory) -> str:
    """One cache folder for the pinned runs: a calibration, a label set or a loaded trajectory is
    computed once for all of them (the caches are keyed by what they are made from, so a run
    reads back what it would compute)."""
    return str(tmp_path_factory.mktemp("reference_cache"))


def headline(result: dict) -> tuple[float, float, float, float]:
    e = result["ekf_rmse"]
    return result["velocity_rmse"]["norm"], e["v_north"], e["v_east"], result["position_rmse_m"]


@pytest.mark.slow
@pytest.mark.xdist_group("reference_metrics")  # one process: A-KIT loaded and the floor navigated once
@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_the_results_tables_headline_metrics_are_where_they_were_recorded(name, akit_root, tmp_path, shared_cache):
    overrides, pinned = REFERENCE[name]
    r = run_app(*overrides, f"data.root={akit_root}", "tracking=off", "figures=false", f"cache_dir={shared_cache}",
                f"hydra.run.dir={tmp_path}")
    assert r.returncode == 0, r.stderr
    got = json.loads((tmp_path / "metrics.json").read_text())["trajectories"]
    moved = {(n, k): (value, round(now, 5)) for n, values in pinned.items()
             for k, value, now in zip(("v_norm", "ekf_v_n", "ekf_v_e", "position_rmse_m"), values, headline(got[n]))
             if abs(now - value) > TOLERANCE * abs(value)}
    assert not moved, f"{name} moved (pinned, now): {moved}; re-run docs/results.md's table and move the pin"
