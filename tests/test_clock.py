"""The DVL's clock and GT's point (issue 24): GT interpolated and moved to the IMU, the clock
offset fitted against GT and from the IMU alone on the simulator's known offset, and on A-KIT."""

import json

import numpy as np
import pytest

from dvlprob import config
from dvlprob.build import installation_fit
from dvlprob.calibration import installation
from dvlprob.config import SimConfig
from dvlprob.config.registry import composed
from dvlprob.data.sim import simulate_trajectory
from dvlprob.rotations import cross
from tests.conftest import run_app

#: The simulated DVL's clock offset of ``conf/dvl_error/time_offset.yaml`` [s].
TRUE_OFFSET = 0.7
#: Missions of the simulator's defaults (turns, speed and depth changes) with that offset.
SIM = ["data=sim", "+dvl_error=time_offset", "data.sim.n_trajectories=4", "data.train=[1,2,3]", "data.test=[4]"]


@pytest.fixture(scope="module")
def offset_missions():
    sim = SimConfig(dvl_time_offset_s=TRUE_OFFSET)
    return [simulate_trajectory(n, sim) for n in (1, 2, 3, 4)]


def test_gt_is_interpolated_exactly_at_its_epochs_and_moved_to_a_point_by_its_rotation(offset_missions):
    traj = offset_missions[0]
    gt = traj.gt
    at = gt.at(gt.t)
    for field in ("lat", "lon", "alt", "v_ned", "euler"):
        assert np.array_equal(getattr(at, field), getattr(gt, field)), field  # bit for bit: none reproduces
    mid = gt.at(0.5 * (gt.t[1:] + gt.t[:-1]))
    np.testing.assert_allclose(mid.v_ned, 0.5 * (gt.v_ned[1:] + gt.v_ned[:-1]), atol=1e-12)
    with pytest.raises(ValueError, match="GT spans"):
        gt.at(np.array([gt.t[-1] + 1.0]))
    # a point 2 m ahead moves with v + w x r in the body frame, and sits 2 m ahead
    r = np.array([2.0, 0.0, 0.0])
    ahead = gt.at_point(r)
    np.testing.assert_allclose(ahead.v_body, gt.v_body + cross(gt.body_rate(), r), atol=1e-12)
    assert np.allclose(np.hypot(*(np.column_stack([ahead.lat - gt.lat, (ahead.lon - gt.lon) * np.cos(gt.lat)]) * 6.37e6).T),
                       2.0, rtol=0.01)


def test_calibrate_finds_the_simulated_clock_offset_of_every_training_mission(tmp_path, sim_root):
    """The default manoeuvres with a 0.7 s offset: every training mission's d within 0.05 s and 3
    standard errors of the truth (measured 0.69 +- 0.007 each); the JSON holds what is printed."""
    out = tmp_path / "cal.json"
    proc = run_app("calibrate", *SIM, f"data.root={sim_root}", "data.dvl_time_offsets=gt", "--json", str(out),
                   f"cache_dir={tmp_path}/cache")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    found = json.loads(out.read_text())
    assert set(found["time_offset_s"]) == {"1", "2", "3"} and "lever_x_m" in found["installation"]
    for n, d in found["time_offset_s"].items():
        assert abs(d["value"] - TRUE_OFFSET) < min(0.05, 3 * d["std"]), (n, d)
    assert "1.00" not in proc.stdout and f"{found['time_offset_s']['1']['value']:.3f}" in proc.stdout


def test_the_offset_from_the_imu_alone(offset_missions):
    """``imu`` (the DVL's velocity differences against the IMU's acceleration, no GT but the start)
    within 0.2 s of the truth on the manoeuvring missions, with a std below 0.2 s (the online
    state's test is in test_dvl_states.py)."""
    cfg = config.load(composed(["data=sim"]))
    for traj in offset_missions:
        d, sd = installation.imu_time_offset(traj, installation_fit(cfg).imu_fit)
        assert abs(d - TRUE_OFFSET) < 0.2 and 0 < sd < 0.2, (traj.number, d, sd)


def test_akit_offsets_make_the_dvl_agree_with_gt(tmp_path, akit_root):
    """A-KIT with its clock offsets fitted against GT on 2, 3 and 10 (and GT at the IMU's point):
    ``check-data --json`` passes 2, 3 and 10 on the DVL check (worst axis at t + d <= 0.02 m/s;
    before, 0.07-0.08 at the stamps), and ``calibrate --json`` gives every trajectory's d with its
    std, from the calibration check-data made (the cache), and each trajectory's installation
    test. The filter's consistency with them is
    in test_real_dvl.py (NIS on 12), without them in test_app.py."""
    check = tmp_path / "check.json"
    common = ["data=akit", f"data.root={akit_root}", "data.train=[2,3,10]", "data.test=[13]", f"cache_dir={tmp_path}/cache"]
    proc = run_app("check-data", *common, "--json", str(check))
    assert proc.returncode == 0, proc.stdout + proc.stderr  # nothing flagged
    found = json.loads(check.read_text())["trajectories"]
    # each trajectory's own lever arm tested against the common one; 3 training trajectories are
    # too few for the dispersion, so nothing is decided (the rule: tests/test_calibrate.py)
    assert all(0 <= t["installation_test"]["p_value"] <= 1 and t["installation_test"]["rejects_common"] is None
               for t in found.values()), found
    for n in ("2", "3", "10"):
        t = found[n]
        assert max(t["dvl_gt_rms_after"]) <= 0.02 < max(t["dvl_gt_rms_lever_arm"]) and 1.4 < t["time_offset_s"] < 1.6, t
    cal = tmp_path / "cal.json"
    assert run_app("calibrate", *common, "--json", str(cal)).returncode == 0
    offsets = json.loads(cal.read_text())["time_offset_s"]
    assert set(offsets) == {"2", "3", "10"} and all(0 < o["std"] < 0.1 for o in offsets.values())
    assert {o["value"] for o in offsets.values()} == {found[n]["time_offset_s"] for n in ("2", "3", "10")}
