"""The runs of a sweep, read back through the MLflow API: one row per configuration with what
names it in the report (its label, its estimator's title) and every logged metric."""

from __future__ import annotations

import json
from functools import lru_cache

import mlflow
import pandas as pd
from omegaconf import OmegaConf

from dvlprob.config.registry import CONF_DIR
from dvlprob.data.trajectory import label_order
from dvlprob.tracking import BASELINE_TAG, TITLE_TAG

#: Estimator settings a kernel ablation varies; runs that differ in them get the ablation table.
ABLATION_KEYS = ("kernels", "ard")
#: Missing-beam scenarios (conf/dropout) from none to worst; others follow in name order.
DROPOUT_ORDER = ("none", "p10", "p25", "dead3", "dead12", "outage30", "p25_outage30")
#: DVL error scenarios (conf/dvl_error) in the order of the report; others follow in name order.
ERROR_ORDER = ("eqn7", "misalignment", "beam_scale", "speed_noise")


def in_order(runs: pd.DataFrame, column: str, order: tuple[str, ...]) -> list[str]:
    """The values of ``column`` in the runs, those of ``order`` first in its order, then the rest
    by name (``DROPOUT_ORDER`` for ``scenario``, ``ERROR_ORDER`` for ``error``)."""
    present = set(runs[column])
    return [s for s in order if s in present] + sorted(present - set(order))


def ordered(block: pd.DataFrame) -> pd.DataFrame:
    """Rows of the classical baselines first (LS), then the learned estimators, each by title
    (BeamsNet, MOGPR, MOGPRSensor, a user's own by its title), then by label."""
    return block.assign(_r=~block["baseline"].astype(bool)).sort_values(["_r", "title", "label"])


@lru_cache
def estimator_info(name: str, target: str | None = None) -> tuple[str, bool]:
    """The ``title`` and ``baseline`` of the estimator a run used, for a run made before they were
    logged as its tags (``tracking.TITLE_TAG``), from its class: the one its logged ``_target_``
    names, or for a run made before estimators named their class, the one of the built-in YAML of
    its name. ``(name, False)`` when no class is found."""
    from dvlprob.estimators import estimator_class  # torch: only for such older runs

    if not isinstance(target, str):
        path = CONF_DIR / "estimator" / f"{name}.yaml"
        target = OmegaConf.load(path).get("_target_") if path.is_file() else None
    try:
        cls = estimator_class(target) if target else None
    except ValueError:
        cls = None
    return (cls.title or name, cls.baseline) if cls is not None else (name, False)


def trajectories(runs: pd.DataFrame) -> list[str]:
    """The names of the runs' trajectories (``traj<name>/`` metrics): numbers in order, then names."""
    names = {c.split("/")[0][4:] for c in runs.columns if c.startswith("traj") and "/velocity_rmse_" in c}
    return sorted(names, key=label_order)


def collect(uri: str, experiment: str) -> pd.DataFrame:
    """One row per configuration (the newest FINISHED child run per config key, and per row of
    the report: a run made before a config key existed is superseded by a newer one that the
    report shows the same way): run id, estimator, bias, and every logged metric."""
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=[experiment], filter_string="attributes.status = 'FINISHED'")
    if runs.empty:
        raise SystemExit(f"report: no finished runs in MLflow experiment {experiment!r} at {uri}")
    runs = runs[runs["tags.dvlprob.config_key"].notna()].sort_values("start_time", ascending=False)
    runs = runs.drop_duplicates("tags.dvlprob.config_key")
    def param(name: str, default: str | None = None) -> pd.Series:
        """A logged parameter; enum values logged as ``Class.value`` by older runs read as ``value``."""
        if f"params.{name}" not in runs:
            return pd.Series(default, index=runs.index)
        return runs[f"params.{name}"].map(lambda v: v.split(".")[-1] if isinstance(v, str) and v[:1].isupper() else v)

    out = pd.DataFrame({"run_id": runs["run_id"], "estimator": runs["params.estimator.name"],
                        "bias": runs["params.dvl.bias"].astype(float),
                        "scale": param("dvl.scale_factor", "0.0").astype(float),
                        "covariance": param("estimator.covariance"), "error_model": param("error_model.name", "white"),
                        "scenario": param("dvl.scenario", "none"), "update": param("ekf.update", "velocity"),
                        "constraint": param("ekf.motion_constraint", "True"),
                        "dvl_states": param("ekf.dvl_states", "[]"), "aiding": param("ekf.aiding", "[]"),
                        "error": param("dvl.error", "eqn7"), "truth": param("data.truth", "dvl"),
                        "noise_model": param("estimator.noise_model", "constant"),
                        "labels": param("data.labels.source", "smoother"),
                        "linear_mean": param("estimator.linear_mean"), "target": runs.get("params.estimator._target_"),
                        "clock": param("data.dvl_time_offsets", "none"), "gt_point": param("data.installation", "configured"),
                        "reference": param("data.reference", "dvl"), "gt_velocity": param("data.gt_velocity", "recorded"), "correction": param("estimator.correction"),
                        **{k: runs.get(f"params.estimator.{k}") for k in ABLATION_KEYS}})
    titles, baselines = (runs.get(f"tags.{t}", pd.Series(None, index=runs.index)) for t in (TITLE_TAG, BASELINE_TAG))
    out["title"], out["baseline"] = zip(*((title, baseline == "True") if isinstance(title, str) else estimator_info(n, t)
                                          for n, t, title, baseline in zip(out["estimator"], out["target"], titles,
                                                                           baselines)))
    out["label"] = [label(*r) for r in out[["estimator", "covariance", "error_model", "update", "constraint", "dvl_states",
                                            "truth", "noise_model", "labels", "linear_mean",
                                            "target", "correction", "title"]].itertuples(index=False)]
    shown = ["label", "bias", "scale", "scenario", "error", "aiding", *ABLATION_KEYS]
    keep = ~out[shown].astype(str).duplicated()  # runs are newest first
    runs, out = runs[keep.to_numpy()], out[keep]
    metrics = runs[[c for c in runs.columns if c.startswith("metrics.")]]
    metrics.columns = [c[len("metrics."):] for c in metrics.columns]
    return pd.concat([out, metrics], axis=1).reset_index(drop=True)


def label(estimator: str, covariance: str | None, error_model: str | None, update: str | None = "velocity",
          constraint: str | None = "True", dvl_states: str | None = "[]", truth: str | None = "dvl",
          noise_model: str | None = "constant", labels: str | None = "smoother",
          linear_mean: str | None = None, target: str | None = None, correction: str | None = None,
          title: str | None = None) -> str:
    """A row's name: the estimator's title (``title``, else ``estimator_info``), ``(honest R)`` for LS with the propagated covariance,
    ``(smoothed labels)`` for a model trained without a reference velocity (``data.truth=smoothed``;
    ``(GT labels)`` with ``data.labels.source=gt``, their bound), ``[linear]`` for a calibrated LS
    with the linear correction,
    ``[speed noise]`` for a sensor whose beam noise grows with the speed, ``+ mounting`` for one
    with the DVL's misalignment in its mean,
    ``+ GM R`` with the Gauss-Markov error model, ``+ DVL states (...)`` with DVL error states in the
    filter (``ls_selfcal``), ``[beams]`` with the tightly coupled update, ``[no MC]`` without the
    motion constraint."""
    text = title if isinstance(title, str) else estimator_info(estimator, target)[0]
    if estimator == "ls" and covariance == "propagated":
        text += " (honest R)"
    if truth == "smoothed" and estimator != "ls":
        text += " (GT labels)" if labels == "gt" else " (smoothed labels)"
    text += " + mounting" if linear_mean == "mounting" else ""
    text += " [linear]" if correction == "linear" else ""
    text += " [speed noise]" if noise_model == "speed" else ""
    text += " + GM R" if error_model == "gauss_markov" else ""
    states = json.loads(dvl_states) if isinstance(dvl_states, str) else []
    text += f" + DVL states ({', '.join(states)})" if states else ""
    text += " [beams]" if update == "beams" else ""
    return text + (" [no MC]" if constraint == "False" else "")
