"""The filter over a trajectory and its scores against GT, as the tests need them: what a run does
per test trajectory (``dvlprob.nav.mission.navigate``, ``dvlprob.run.scores.filter_scores``), from
an ``ekf`` group's config (``dvlprob.build.filter_setup``)."""

from dvlprob.build import filter_setup
from dvlprob.nav.measurements import DVLMount, velocity_updates
from dvlprob.nav.mission import navigate
from dvlprob.run.scores import filter_scores


def scored(traj, measurements, cfg, aids=None):
    """The filter (and smoother, ``cfg.smoother``) of the EKFConfig ``cfg`` through
    ``measurements`` and the aiding ``aids`` (each at its own time): its result and scores."""
    res, smoothed = navigate(traj, measurements, filter_setup(cfg), aids)
    return res, filter_scores(traj, res, smoothed)


def filter_run(traj, v, R, cfg, mount=DVLMount(), aids=None):
    """``scored`` with velocity updates: the velocity v (E, 3) with covariance R (E, 3, 3)."""
    return scored(traj, velocity_updates(v, R, mount), cfg, aids)

