"""Where the navigation's configuration becomes objects (lightning-hydra-template's ``train.py``:
instantiate, then pass objects on; botorch's ``construct_inputs``): the ``ekf`` group's filter
setup and state layout, the ``dvl`` group's mount (the estimator is instantiated from its group
by ``run.job.build_estimator``, the data by ``dvlprob.datasets``). Everything below it
(``dvlprob.nav``, ``dvlprob.data``) takes these objects, never the config. A variant of the filter (the
yardsticks' without DVL states, the labels' with beams and aiding) is the same call with the
keys it changes as arguments."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from dvlprob.config import DVLConfig, EKFConfig
from dvlprob.dvl import mounting_dcm
from dvlprob.nav.aiding import AidingSensors
from dvlprob.nav.measurements import DVLMount
from dvlprob.nav.mission import FilterSetup
from dvlprob.nav.states import SIZES, StateLayout, block
from dvlprob.units import DEG_PER_HOUR, DEG_PER_SQRT_HOUR, UG


def state_layout(ekf: EKFConfig) -> StateLayout:
    """The core 12 states, then position (with any aiding) and the DVL states of ``ekf``, with
    their P0 std and noise densities in SI (``dvlprob.nav.states``)."""
    blocks = [block("v", ekf.p0_velocity, ekf.accel_vrw_ug_rthz * UG),
              block("psi", np.deg2rad(ekf.p0_attitude_deg), ekf.gyro_arw_dpsh * DEG_PER_SQRT_HOUR),
              block("b_a", ekf.p0_accel_bias_ug * UG, ekf.accel_bias_rw_ug_rts * UG),
              block("b_g", ekf.p0_gyro_bias_dph * DEG_PER_HOUR, ekf.gyro_bias_rw_dph_rts * DEG_PER_HOUR)]
    if ekf.aiding:
        blocks.append(block("p", ekf.p0_position_m, 0.0))
    dvl = {"scale_factor": (ekf.p0_scale_factor, ekf.scale_factor_rw_rts),
           "misalignment": (np.deg2rad(ekf.p0_misalignment_deg), np.deg2rad(ekf.misalignment_rw_deg_rts)),
           "beam_bias": (ekf.p0_beam_bias_mps, ekf.beam_bias_rw_mps_rts),
           "time_offset": (ekf.p0_time_offset_s, ekf.time_offset_rw_s_rts)}
    blocks += [block(name, *dvl[name]) for name in SIZES if name in ekf.dvl_states]
    return StateLayout(tuple(blocks))


def filter_setup(ekf: EKFConfig, **variant: Any) -> FilterSetup:
    """The navigation run of the ``ekf`` group, with the keys of ``variant`` (``EKFConfig``'s
    fields) changed: ``filter_setup(cfg.ekf, dvl_states=[])``."""
    ekf = dataclasses.replace(ekf, **variant) if variant else ekf
    constraint = ((tuple(ekf.constraint_std_mps), tuple(ekf.constraint_time_s)) if ekf.motion_constraint else None)
    return FilterSetup(layout=state_layout(ekf), covariance_interval_s=ekf.covariance_interval_s,
                       gate_probability=ekf.gate_probability, constraint=constraint,
                       aiding=AidingSensors(tuple(ekf.aiding), ekf.depth_std_m, ekf.fix_std_m, ekf.fix_interval_s),
                       smoother=ekf.smoother == "rts")


def dvl_mount(dvl: DVLConfig) -> DVLMount:
    """The configured installation: ``dvl.lever_arm_m`` and ``dvl.mounting_deg`` (roll, pitch,
    yaw of the DVL frame in the body frame)."""
    return DVLMount(np.asarray(dvl.lever_arm_m, dtype=float), mounting_dcm(dvl.mounting_deg))
