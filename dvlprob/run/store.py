"""What a job keeps between runs, and under which key: trained models, self-supervised labels and
the pointer to a finished run folder, in ``cache_dir``, each named by a hash of what made it.

A key is the ``digest`` of the resolved config less what does not change the result
(``NOT_IN_KEY``), less the keys added after results were cached at the value that reproduces them
(``NEUTRAL``, the key-compatibility table), with the estimator's training version. Parallel sweep
jobs that need the same model train it once: the first holds the model's lock while it trains,
the others wait for it and load the result; files are written atomically.
"""

from __future__ import annotations

import copy
import json
import logging
from pathlib import Path
from typing import Any, Callable

import numpy as np

from dvlprob.config import VelocityTruth
from dvlprob.estimators import Estimator
from dvlprob.files import atomic_write, digest, file_lock

log = logging.getLogger(__name__)

#: Config parts that do not change a result, left out of its key.
NOT_IN_KEY = ("tracking", "progress", "cache_dir", "figures")
#: Config keys added after results and models were cached, at the value that reproduces what was
#: computed before them (issue 19: the DVL error scenarios, the simulator's straight missions, the
#: sensor's noise model; issue 24: the DVL's clock): left out of every key at that value, so that
#: earlier runs and models keep their keys.
NEUTRAL = {("dvl", "error"): "eqn7", ("dvl", "true_mounting_deg"): None, ("dvl", "beam_scale"): [0.0] * 4,
           ("dvl", "noise_speed_coeff"): 0.0, ("data", "sim", "straight"): [], ("estimator", "noise_model"): "constant",
           # issue 24: the DVL's clock
           ("data", "dvl_time_offsets"): "none", ("data", "installation"): "configured",
           ("data", "gt_lever_arm_m"): [0.0, 0.0, 0.0], ("dvl", "time_offset_s"): 0.0, ("dvl", "true_time_offset_s"): 0.0,
           ("data", "sim", "dvl_time_offset_s"): 0.0, ("ekf", "p0_time_offset_s"): 1.0,
           ("ekf", "time_offset_rw_s_rts"): 0.0}
#: Config keys that say how a result is made, not what it is, left out of every key whatever their
#: value: an estimator's class path (its ``name`` is in the key; a module may move without its
#: models being trained again).
HOW = (("estimator", "_target_"),)


def keyed(params: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``params`` less the ``NEUTRAL`` keys at their neutral value, the ``HOW`` keys,
    and ``data.labels`` unless the labels are used (``data.truth=smoothed``)."""
    out = copy.deepcopy(params)
    for (*path, key), neutral in NEUTRAL.items():
        node = section(out, path)
        if key in node and node[key] == neutral:
            del node[key]
    for *path, key in HOW:
        section(out, path).pop(key, None)
    if "data" in out and out["data"].get("truth") != VelocityTruth.smoothed.value:
        out["data"].pop("labels", None)
    return out


def section(tree: dict[str, Any], path: list[str]) -> dict[str, Any]:
    """The dict at ``path`` in a config tree, or an empty one where there is none."""
    for part in path:
        tree = tree.get(part) if isinstance(tree, dict) else None
    return tree if isinstance(tree, dict) else {}


def versioned_key(key: dict[str, Any], training_version: int) -> str:
    """The config key of ``key`` with the estimator's training version; version 1 adds nothing,
    so that models and runs made before versions existed keep their keys."""
    return digest(key if training_version == 1 else {**key, "training_version": training_version})


def result_key(params: dict[str, Any], training_version: int) -> str:
    """What a run's results depend on: the config, and the estimator's training version."""
    return versioned_key({k: v for k, v in keyed(params).items() if k not in NOT_IN_KEY}, training_version)


def model_key(params: dict[str, Any], root: Path, estimator: Estimator) -> str:
    """What a trained model depends on: estimator (less its prediction-only settings, with its
    training version), beams, training split, seed and the data."""
    params = keyed(params)
    data = {k: params["data"][k] for k in ("train", "truth", "sim", "labels") if k in params["data"]}
    settings = {k: v for k, v in params["estimator"].items() if k not in estimator.prediction_settings}
    labelling = {"ekf": params["ekf"]} if "labels" in data else {}  # the smoother's settings make the labels
    return versioned_key({"estimator": settings, "error_model": params["error_model"], "dvl": params["dvl"],
                          "data": data, "root": str(root.resolve()), "seed": params["seed"], **labelling},
                         estimator.training_version)


def labels_key(params: dict[str, Any], root: Path, labelled: list[int]) -> str:
    """What the self-supervised labels of trajectories ``labelled`` depend on: the data and its
    split, the beams, the filter that makes them and the seed."""
    p = keyed(params)
    return digest({"data": {k: p["data"][k] for k in ("train", "sim", "labels")}, "dvl": p["dvl"], "ekf": p["ekf"],
                   "seed": p["seed"], "root": str(root.resolve()), "labelled": labelled})


def cached_model(cache_dir: str | None, key: str, estimator: Estimator, make: Callable[[], Estimator],
                 train: Callable[[Estimator], float]) -> tuple[Estimator, float]:
    """``estimator`` trained by ``train`` (which returns its training time [s]), or loaded from
    ``cache_dir/<name>-<key>.pt`` when the same config trained it before (0 s). A cached file that
    does not load (saved by an older version of the model) is replaced by a fresh model from
    ``make()``, trained."""
    if not cache_dir:
        return estimator, train(estimator)
    path = Path(cache_dir) / f"{estimator.name}-{key}.pt"
    with file_lock(path.with_suffix(".lock")):
        if path.is_file():
            try:
                estimator.load(path)
                log.info("trained model from cache %s", path)
                return estimator, 0.0
            except (KeyError, RuntimeError, ValueError) as e:
                log.warning("cached model %s does not load (%r): training again", path, e)
                estimator = make()
        seconds = train(estimator)
        with atomic_write(path) as tmp:
            estimator.save(tmp)
    return estimator, seconds


def cached_labels(cache_dir: str | None, key: str, numbers: list[int], make: Callable[[], list[np.ndarray]]
                  ) -> list[np.ndarray]:
    """The labels of trajectories ``numbers`` (one (M, 3) array each) that ``make()`` computes, or
    read from ``cache_dir/labels/<key>.npz``."""
    path = Path(cache_dir) / "labels" / f"{key}.npz" if cache_dir else None
    if path is not None and path.is_file():
        cached = np.load(path)
        return [cached[str(n)] for n in numbers]
    velocity = make()
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, ".npz") as tmp:  # np.savez appends .npz to a name without it
            np.savez(tmp, **{str(n): v for n, v in zip(numbers, velocity)})
    return velocity


def completed_folder(cache_dir: str | None, key: str) -> Path | None:
    """The run folder of an earlier job of this config whose metrics.json is complete (its
    tracking may have failed), from ``cache_dir/results/<key>.json``."""
    pointer = Path(cache_dir) / "results" / f"{key}.json" if cache_dir else None
    if pointer is None or not pointer.is_file():
        return None
    folder = Path(json.loads(pointer.read_text())["run_dir"])
    metrics = folder / "metrics.json"
    return folder if metrics.is_file() and json.loads(metrics.read_text()).get("complete") else None


def record_completed(cache_dir: str | None, key: str, folder: Path) -> None:
    """Point ``cache_dir/results/<key>.json`` at a complete run folder (written atomically)."""
    if not cache_dir:
        return
    pointer = Path(cache_dir) / "results" / f"{key}.json"
    pointer.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(pointer) as tmp:
        tmp.write_text(json.dumps({"run_dir": str(folder.resolve())}))
