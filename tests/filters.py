"""The filter over a trajectory and its scores against GT, as the tests need them: what a run does
per test trajectory (``dvlprob.nav.mission.navigate``, ``dvlprob.run.scores.filter_scores``)."""

from dvlprob.nav.measurements import DVLMount, velocity_updates
from dvlprob.nav.mission import navigate
from dvlprob.run.scores import filter_scores


def scored(traj, measurements, cfg, aids=None):
    """The filter (and smoother, ``cfg.smoother``) through ``measurements``: its result and scores."""
    res, smoothed = navigate(traj, measurements, cfg, aids)
    return res, filter_scores(traj, res, smoothed)


def filter_run(traj, v, R, cfg, mount=DVLMount(), aids=None):
    """``scored`` with velocity updates: the velocity v (E, 3) with covariance R (E, 3, 3)."""
    return scored(traj, velocity_updates(v, R, mount), cfg, aids)
