"""What a job keeps between runs, and under which key: trained models, self-supervised labels and
the pointer to a finished run folder, in ``cache_dir``, each named by a hash of what made it.

A key is the ``digest`` of the resolved config less what does not change the result
(``NOT_IN_KEY``), less the keys added after results were cached at the value that reproduces them
(``NEUTRAL``, the key-compatibility table), with the estimator's training version. Each entry also
records the content of the data files it was made from (``data_key``): an entry whose data has
changed since (a file fixed in place) is made again, and replaced; the key of unchanged data, and
so of every entry made from it, stays as it was. Parallel sweep jobs that need the same model
train it once: the first holds the model's lock while it trains, the others wait for it and load
the result; files are written atomically.
"""

from __future__ import annotations

import copy
import json
import logging
from pathlib import Path
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

from dvlprob.config import VelocityTruth
from dvlprob.data import data_files
from dvlprob.estimators import Estimator
from dvlprob.files import atomic_write, content_digest, digest, file_lock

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
           ("ekf", "time_offset_rw_s_rts"): 0.0,
           # issue 25: impossible DVL samples are missing pings (none in any data before it)
           ("dvl", "max_speed_mps"): 10.0,
           # issue 26: judged against GT
           ("data", "reference"): "dvl", ("data", "gt_velocity"): "recorded", ("estimator", "noise_level"): "likelihood",
           # issue 29: a vehicle's own logs (the recorded DVL's beams and geometry)
           ("dvl", "beam_unit_vectors"): None, ("estimator", "beam_unit_vectors"): None, ("data", "beams"): "synthesized",
           ("data", "start"): None, ("data", "start_heading_deg"): None, ("data", "sim", "beams"): None,
           # issue 31: the training loop's optimiser and L-BFGS's tolerances
           ("estimator", "trainer", "optimizer"): "adam", ("estimator", "trainer", "tolerance_grad"): 1e-5,
           ("estimator", "trainer", "tolerance_change"): 1e-9,
           # ... and a cold L-BFGS fit's start on a subset (Adam ignores it; L-BFGS stops on the same criterion)
           ("estimator", "start_pings"): 1100,
           # issue 42: the navigator's fixed-lag smoother (null: the whole mission, as before)
           ("nav", "smoother_lag_s"): None,
           # issue 49: the IMU's full scale at the navigator's door (no sample of any data before it beyond it)
           ("imu", "accel_range_g"): 30.0, ("imu", "gyro_range_dps"): 800.0}
#: The version of the filter's clock-offset state (issue 30: the epoch moves with its estimate, H
#: from the INS's body acceleration): in the key of every result, model and label made with it, so
#: that those of the earlier model are not taken for its own.
CLOCK_OFFSET_MODEL = 2
#: Config keys that say how a result is made, not what it is, left out of every key whatever their
#: value: an estimator's class path (its ``name`` is in the key; a module may move without its
#: models being trained again).
HOW = (("estimator", "_target_"),
       # the navigator's window for late samples: the batch run's samples come in order (replay's)
       ("nav", "max_delay_s"))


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
    for path in {tuple(p) for *p, _ in [*NEUTRAL, *HOW]}:  # a section the two emptied is not in the key
        if path and section(out, list(path)) == {} and isinstance(section(out, list(path[:-1])).get(path[-1]), dict):
            del section(out, list(path[:-1]))[path[-1]]
    if "data" in out and out["data"].get("truth") != VelocityTruth.smoothed.value:
        out["data"].pop("labels", None)
    offset_states = [*out.get("ekf", {}).get("dvl_states", []), *out.get("data", {}).get("labels", {}).get("dvl_states", [])]
    if "time_offset" in offset_states:
        out["clock_offset_model"] = CLOCK_OFFSET_MODEL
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


def model_parts(params: dict[str, Any], root: Path, estimator: Estimator) -> dict[str, Any]:
    """What a trained model depends on: estimator (less its prediction-only settings), beams,
    training split, seed and the data (``model_key`` hashes it with the training version)."""
    params = keyed(params)
    data = {k: params["data"][k] for k in ("train", "truth", "sim", "labels") if k in params["data"]}
    settings = {k: v for k, v in params["estimator"].items() if k not in estimator.prediction_settings}
    labelling = {"ekf": params["ekf"]} if "labels" in data else {}  # the smoother's settings make the labels
    return {"estimator": settings, "error_model": params["error_model"], "dvl": params["dvl"], "data": data,
            "root": str(root.resolve()), "seed": params["seed"], **labelling}


def model_key(params: dict[str, Any], root: Path, estimator: Estimator) -> str:
    """The hash of ``model_parts`` and the estimator's training version."""
    return versioned_key(model_parts(params, root, estimator), estimator.training_version)


#: What a sweep of the DVL's error changes of a model's parts (``model_parts``): a warm start may
#: come from a model that differs in these alone (``WarmSpot``).
SWEPT = ("dvl", "error_model")


@dataclass(frozen=True)
class WarmSpot:
    """Where a model sits among those a warm start may come from: the hash of its parts less the
    ``SWEPT`` ones (the same estimator, training trajectories, data and seed) and those swept parts."""

    key: str
    position: dict[str, Any]

    @classmethod
    def of(cls, params: dict[str, Any], root: Path, estimator: Estimator) -> "WarmSpot":
        parts = model_parts(params, root, estimator)
        fixed = {k: v for k, v in parts.items() if k not in SWEPT}
        swept = json.loads(json.dumps({k: parts[k] for k in SWEPT}, default=str))  # as its record reads back
        return cls(versioned_key(fixed, estimator.training_version), swept)

    def distance(self, other: dict[str, Any]) -> float:
        """The summed absolute difference of the swept numbers; inf when anything else differs."""
        a, b = flatten_numbers(self.position), flatten_numbers(other)
        if a.keys() != b.keys():
            return float("inf")
        total = 0.0
        for k, x in a.items():
            y = b[k]
            if isinstance(x, float) and isinstance(y, float):
                total += abs(x - y)
            elif x != y:
                return float("inf")
        return total


def flatten_numbers(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Leaves of a JSON tree by dotted path, numbers (not booleans) as floats."""
    if isinstance(tree, dict):
        return {k: v for key, sub in tree.items() for k, v in flatten_numbers(sub, f"{prefix}{key}.").items()}
    if isinstance(tree, list):
        return {k: v for i, sub in enumerate(tree) for k, v in flatten_numbers(sub, f"{prefix}{i}.").items()}
    number = isinstance(tree, (int, float)) and not isinstance(tree, bool)
    return {prefix.rstrip("."): float(tree) if number else tree}


def nearest_model(cache_dir: str, name: str, spot: WarmSpot, data: str, own: Path) -> Path | None:
    """The cached model of estimator ``name`` at ``spot.key`` made from ``data`` whose swept parts
    are nearest to ``spot``'s (``WarmSpot.distance``), read without its lock (its file is written
    atomically, before its ``.warm.json``): a warm start never waits on another job."""
    best, best_distance = None, float("inf")
    for record in sorted(Path(cache_dir).glob(f"{name}-*.pt.warm.json")):
        path = record.with_name(record.name.removesuffix(".warm.json"))
        if path == own or not path.is_file() or made_from(path) != data:
            continue
        entry = json.loads(record.read_text())
        distance = spot.distance(entry["position"]) if entry["key"] == spot.key else float("inf")
        if distance < best_distance:
            best, best_distance = path, distance
    return best


def labels_key(params: dict[str, Any], root: Path, labelled: list[int]) -> str:
    """What the self-supervised labels of trajectories ``labelled`` depend on: the data and its
    split, the beams, the filter that makes them and the seed."""
    p = keyed(params)
    return digest({"data": {k: p["data"][k] for k in ("train", "sim", "labels")}, "dvl": p["dvl"], "ekf": p["ekf"],
                   "seed": p["seed"], "root": str(root.resolve()), "labelled": labelled})


def data_key(cache_dir: str | None, root: Path, numbers: list[int]) -> str:
    """The content of trajectories ``numbers``' files under ``root`` (``files.content_digest``, with
    its stat check in ``cache_dir/file_digests.json``)."""
    paths = [p for n in sorted(set(numbers)) for p in data_files(root, n)]
    return content_digest(paths, Path(cache_dir) / "file_digests.json" if cache_dir else None)


def made_from(path: Path) -> str | None:
    """The data key a cached entry records (``<entry>.data``), None for an entry without one."""
    record = path.with_name(path.name + ".data")
    return record.read_text().strip() if record.is_file() else None


def record_data(path: Path, data: str) -> None:
    """Record which data a cached entry was made from, beside it (atomically)."""
    with atomic_write(path.with_name(path.name + ".data")) as tmp:
        tmp.write_text(data)


def cached_model(cache_dir: str | None, key: str, estimator: Estimator, make: Callable[[], Estimator],
                 train: Callable[[Estimator], float], data: str, spot: WarmSpot | None = None
                 ) -> tuple[Estimator, float]:
    """``estimator`` trained by ``train`` (which returns its training time [s]), or loaded from
    ``cache_dir/<name>-<key>.pt`` when the same config trained it before on the same data (``data``,
    ``data_key``; 0 s). A cached file of other data, or that does not load (saved by an older
    version of the model), is replaced by a fresh model from ``make()``, trained. A model trained
    here starts from the nearest cached one at ``spot`` (``nearest_model``) when the estimator
    fits to convergence (``Estimator.can_warm_start``), and is recorded at ``spot`` for others."""
    if not cache_dir:
        return estimator, train(estimator)
    path = Path(cache_dir) / f"{estimator.name}-{key}.pt"
    with file_lock(path.with_suffix(".lock")):
        if path.is_file() and made_from(path) != data:
            log.warning("cached model %s was trained on other data (its files have changed since): training again", path)
        elif path.is_file():
            try:
                estimator.load(path)
                log.info("trained model from cache %s", path)
                return estimator, 0.0
            except (KeyError, RuntimeError, ValueError) as e:
                log.warning("cached model %s does not load (%r): training again", path, e)
                estimator = make()
        start = nearest_model(cache_dir, estimator.name, spot, data, path) if spot and estimator.can_warm_start() else None
        if start is not None:
            log.info("warm start from %s", start)
            estimator.warm = (torch.load(start, weights_only=True), start.name)
        seconds = train(estimator)
        with atomic_write(path) as tmp:
            estimator.save(tmp)
        record_data(path, data)
        if spot is not None:
            with atomic_write(path.with_name(path.name + ".warm.json")) as tmp:
                tmp.write_text(json.dumps({"key": spot.key, "position": spot.position}, default=str))
    return estimator, seconds


def cached_labels(cache_dir: str | None, key: str, numbers: list[int], make: Callable[[], list[np.ndarray]],
                  data: str) -> list[np.ndarray]:
    """The labels of trajectories ``numbers`` (one (M, 3) array each) that ``make()`` computes, or
    read from ``cache_dir/labels/<key>.npz`` when they were made from the same data (``data``)."""
    path = Path(cache_dir) / "labels" / f"{key}.npz" if cache_dir else None
    if path is not None and path.is_file() and made_from(path) == data:
        cached = np.load(path)
        return [cached[str(n)] for n in numbers]
    velocity = make()
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, ".npz") as tmp:  # np.savez appends .npz to a name without it
            np.savez(tmp, **{str(n): v for n, v in zip(numbers, velocity)})
        record_data(path, data)
    return velocity


def completed_folder(cache_dir: str | None, key: str, data: str) -> Path | None:
    """The run folder of an earlier job of this config on the same data (``data``) whose
    metrics.json is complete (its tracking may have failed), from ``cache_dir/results/<key>.json``."""
    pointer = Path(cache_dir) / "results" / f"{key}.json" if cache_dir else None
    if pointer is None or not pointer.is_file():
        return None
    record = json.loads(pointer.read_text())
    folder = Path(record["run_dir"])
    metrics = folder / "metrics.json"
    if record.get("data") != data or not metrics.is_file():
        return None
    return folder if json.loads(metrics.read_text()).get("complete") else None


def record_completed(cache_dir: str | None, key: str, folder: Path, data: str) -> None:
    """Point ``cache_dir/results/<key>.json`` at a complete run folder made from ``data`` (written
    atomically)."""
    if not cache_dir:
        return
    pointer = Path(cache_dir) / "results" / f"{key}.json"
    pointer.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(pointer) as tmp:
        tmp.write_text(json.dumps({"run_dir": str(folder.resolve()), "data": data}))
