"""Does an EM-style second pass improve the self-supervised labels (issue 19)?

    .venv/bin/python benchmarks/label_iteration.py [--missions 1 2 3 4 5 6] [--scenario misalignment]

On simulated missions with eq. (eqn:7)'s bias 0.011, a 1% scale factor and a DVL error scenario
(``conf/dvl_error``), it makes the labels of ``data.truth=smoothed`` (pass 0: LS with its honest R
through the self-calibrating smoother, ``dvlprob.labels``), trains MOGPRSensor on them, runs the
smoother again on the sensor's corrected beams and variances (pass 1), trains again, and prints
both passes side by side in one run: the labels' RMSE and mean error against the simulator's truth
per axis, and the scale factor the sensor finds from them. The second pass stays out of the
package unless it lowers the labels' error.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from omegaconf import OmegaConf

from dvlprob import labels
from dvlprob.beams import synthesize_beams
from dvlprob.build import beam_source, labeller
from dvlprob.config import Config, DataConfig, DVLConfig, LSConfig, SimConfig
from dvlprob.config.registry import CONF_DIR
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix
from dvlprob.estimators import MOGPRSensor


def scenario(name: str) -> dict:
    """The ``dvl`` keys of a ``conf/dvl_error`` preset."""
    return {k: v for k, v in OmegaConf.to_container(OmegaConf.load(CONF_DIR / "dvl_error" / f"{name}.yaml")).items()}


def sensor_scale(est: MOGPRSensor) -> float:
    """The scale factor of a sensor's GLS slopes along v_x, averaged over the Janus beams (where a
    misalignment's part cancels, ``tests/test_labels.py``)."""
    T = janus_matrix()
    return float(np.mean(est.cache.mean_A[:, 0] * est.y_std / est.x_std[0] / T[:, 0]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    parser.add_argument("--scenario", default="misalignment")
    args = parser.parse_args()
    cfg = Config(data=DataConfig(name="sim", root="unused"), estimator=vars(LSConfig()),
                 dvl=DVLConfig(bias=0.011, scale_factor=0.01, noise_std=0.02, **scenario(args.scenario)))
    trajs = [simulate_trajectory(n, SimConfig()) for n in args.missions]
    how = labeller(cfg)
    beams = [synthesize_beams(t, beam_source(cfg))[0] for t in trajs]
    sensor = None
    print(f"missions {args.missions}, scenario {args.scenario}, bias 0.011, scale 0.01, noise 0.02")
    print(f"{'pass':>4} {'labels RMSE x/y/z [m/s]':>24} {'labels mean x/y/z [m/s]':>26} {'sensor s':>9} {'time [s]':>9}")
    for step in range(2):
        start = time.perf_counter()
        velocity = [labels.smoothed_velocity(t, b, how, sensor) for t, b in zip(trajs, beams)]
        q = labels.label_quality(trajs, velocity, beams, how)
        v, b = np.concatenate(velocity), np.concatenate(beams)
        ok = np.isfinite(v).all(1)
        sensor = MOGPRSensor(linear_mean="mounting", subsample=2).fit(b[ok], v[ok])
        print(f"{step:>4} {axes(q['rmse'], '.4f'):>24} {axes(q['mean'], '+.4f'):>26} {sensor_scale(sensor):9.4f} "
              f"{time.perf_counter() - start:9.1f}")
    print(f"raw LS on the same beams: RMSE {axes(q['raw_ls']['rmse'], '.4f')}, mean {axes(q['raw_ls']['mean'], '+.4f')}")


def axes(values: dict[str, float], fmt: str) -> str:
    return " ".join(format(values[a], fmt) for a in "xyz")


if __name__ == "__main__":
    main()
