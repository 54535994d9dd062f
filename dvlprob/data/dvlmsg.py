"""DVL messages by their fields, not their names: one table of the DVL message families in the
field (``FAMILIES``), each a mapping from dvlprob's names to the field paths of the family's own
definition, with the family's validity conventions. A bag's DVL topic takes the first family whose
paths all resolve on its first message (``match``), whatever the package calls the type; ``--field
dvl.NAME=PATH`` adds or replaces a path, or maps a vendor type that matches no family.

A path is attribute names joined by dots; ``name[]`` maps the rest of the path over an array of
messages: ``beams[].velocity`` is each beam's velocity. A ``geometry_msgs/Vector3`` reads as x, y, z.

The names (``NAMES``): ``velocity`` (3,), ``velocity_valid`` (bool), ``velocity_covariance`` (9,),
``beams`` (N,) beam velocities, ``beam_valid`` (N,) or one bool for all, ``beam_covariance`` (N,),
``beam_range`` (N,), ``beam_units`` (N, 3) unit vectors, ``fom`` and ``altitude``, and
``coordinate_mode`` (ds_sensor_msgs' raw velocities are beams only in its beam mode, 0).

Decoded, a ping is the velocity (NaN when the DVL says it is invalid), 4 beam velocities (NaN where a
beam is invalid), the unit vectors (NaN where the message has none), the DVL's own velocity
covariance (9, NaN where unknown), its figure of merit and altitude (NaN where invalid or absent).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from dvlprob.core import DataError
from dvlprob.dvl import MIN_BEAMS, N_BEAMS

#: dvlprob's names for what a DVL message carries (the module's docstring).
NAMES = ("velocity", "velocity_valid", "velocity_covariance", "beams", "beam_valid", "beam_covariance", "beam_range",
         "beam_units", "fom", "altitude", "coordinate_mode")
#: Nortek's DVLs report an invalid velocity as -32.768 m/s (the nortek_dvl driver takes > -32 as valid).
NORTEK_INVALID_MPS = -32.0
#: ds_sensor_msgs/Dvl's coordinate mode in which raw_velocity holds the beams (DVL_COORD_BEAM).
DS_BEAM_COORDINATES = 0


@dataclass(frozen=True)
class Family:
    """One DVL message family: the types known to carry it (docs/own_vehicle.md; matching is by
    ``paths``), the paths of dvlprob's names in its definition (all must resolve), optional
    paths (read where they resolve), and its validity conventions: a negative covariance means
    invalid (``negative_covariance="invalid"``, the UUV Simulator/REP convention) or unknown; a
    velocity component at or below ``invalid_below`` is the vendor's invalid value; a beam range
    below 0 is an invalid beam; an altitude below 0 is none (Water Linked's -1)."""

    name: str
    types: tuple[str, ...]
    paths: dict[str, str]
    optional: dict[str, str] = field(default_factory=dict)
    negative_covariance: str = "invalid"
    invalid_below: float | None = None


#: The DVL message families, in the order they are tried.
FAMILIES: tuple[Family, ...] = (
    Family("marine_acoustic_msgs", ("marine_acoustic_msgs/msg/Dvl",),
           {"velocity": "velocity", "velocity_covariance": "velocity_covar", "beams": "beam_velocity",
            "beam_units": "beam_unit_vec", "beam_covariance": "beam_velocity_covar"},
           {"beam_valid": "beam_velocities_valid", "altitude": "altitude"}),
    Family("ds_sensor_msgs", ("ds_sensor_msgs/msg/Dvl",),
           {"velocity": "velocity", "velocity_covariance": "velocity_covar", "beams": "raw_velocity",
            "beam_units": "beam_unit_vec", "coordinate_mode": "coordinate_mode"},
           {"altitude": "altitude"}, negative_covariance="unknown"),
    Family("waterlinked", ("waterlinked_a50_ros_driver/msg/DVL", "dvl_msgs/msg/DVL"),
           {"velocity": "velocity", "velocity_valid": "velocity_valid", "beams": "beams[].velocity",
            "beam_valid": "beams[].valid", "fom": "fom"},
           {"velocity_covariance": "covariance", "altitude": "altitude"}),
    Family("uuv_simulator", ("uuv_sensor_ros_plugins_msgs/msg/DVL", "cola2_msgs/msg/DVL", "stonefish_ros/msg/DVL"),
           {"velocity": "velocity", "velocity_covariance": "velocity_covariance", "beams": "beams[].velocity",
            "beam_covariance": "beams[].velocity_covariance", "beam_range": "beams[].range"},
           {"altitude": "altitude"}),
    Family("nortek_dvl", ("nortek_dvl/msg/Dvl",), {"velocity": "velocity", "fom": "figureOfMerit"},
           invalid_below=NORTEK_INVALID_MPS),
    Family("twist", ("geometry_msgs/msg/TwistWithCovarianceStamped",),
           {"velocity": "twist.twist.linear", "velocity_covariance": "twist.covariance"}),
)


def resolve(msg: Any, path: str) -> Any:
    """The value at ``path`` of a deserialised message (the module's path syntax); AttributeError
    where a name is not there."""
    head, _, rest = path.partition(".")
    if head.endswith("[]"):
        items = getattr(msg, head[:-2])
        return [resolve(x, rest) if rest else x for x in items]
    value = getattr(msg, head)
    return resolve(value, rest) if rest else value


def numbers(value: Any) -> np.ndarray:
    """A resolved value as floats: a Vector3 as (3,), a list of them as (N, 3), arrays as they are."""
    if hasattr(value, "x") and hasattr(value, "y") and hasattr(value, "z"):
        return np.array([value.x, value.y, value.z], dtype=float)
    if isinstance(value, (list, tuple)):
        return np.array([numbers(v) for v in value], dtype=float)
    return np.asarray(value, dtype=float)


def fields_of(msg: Any, prefix: str = "", depth: int = 3) -> list[str]:
    """The message's field paths (for an error that lists them), nested ``depth`` deep."""
    out = []
    for name in getattr(msg, "__dataclass_fields__", {}):
        value = getattr(msg, name)
        if name == "header" or depth == 0:
            out.append(prefix + name)
        elif isinstance(value, list) and value and hasattr(value[0], "__dataclass_fields__"):
            out += fields_of(value[0], f"{prefix}{name}[].", depth - 1)
        elif hasattr(value, "__dataclass_fields__"):
            out += fields_of(value, f"{prefix}{name}.", depth - 1)
        else:
            out.append(prefix + name)
    return out


def resolves(msg: Any, path: str) -> bool:
    try:
        resolve(msg, path)
    except (AttributeError, TypeError):
        return False
    return True


def match(msg: Any, msgtype: str, topic: str, given: dict[str, str]) -> Family:
    """The family of a DVL topic's first message, ``msg``: the first of ``FAMILIES`` whose paths
    all resolve, with the ``--field`` paths ``given`` added over it; with none, the given paths
    alone when they name a velocity or beams. A DataError listing the message's fields otherwise,
    or naming a given path that does not resolve."""
    bad = [f"--field dvl.{k}={p}: no such field in {msgtype}" for k, p in given.items() if not resolves(msg, p)]
    if bad:
        raise DataError("; ".join(bad) + f" (its fields: {', '.join(fields_of(msg))})")
    for family in FAMILIES:
        if all(resolves(msg, p) for p in family.paths.values()):
            optional = {k: p for k, p in family.optional.items() if resolves(msg, p)}
            return replace(family, paths={**family.paths, **optional, **given}, optional={})
    if "velocity" in given or "beams" in given:
        return Family(f"{msgtype} (--field)", (msgtype,), dict(given))
    raise DataError(f"--topic dvl={topic}: {msgtype} matches no DVL family dvlprob reads "
                    f"({', '.join(f.name for f in FAMILIES)}); map its fields with --field dvl.NAME=PATH, NAME one "
                    f"of {', '.join(NAMES)} (its fields: {', '.join(fields_of(msg))})")


def padded(x: np.ndarray, n: int = N_BEAMS) -> np.ndarray:
    """The first n entries of x (along its first axis), NaN beyond its end."""
    out = np.full((n, *x.shape[1:]), np.nan)
    out[: min(n, len(x))] = x[:n]
    return out


def decode(family: Family, msg: Any) -> dict[str, np.ndarray]:
    """One message's ping (the module's docstring) by its family's paths and conventions."""
    get = {k: numbers(resolve(msg, p)) for k, p in family.paths.items()}
    v = get["velocity"].copy() if "velocity" in get else np.full(3, np.nan)
    cov = get.get("velocity_covariance", np.full(9, np.nan)).ravel()
    cov = (cov.reshape(6, 6)[:3, :3].ravel() if cov.size == 36 else cov[:9]).copy()
    if cov[0] < 0:  # the -1 convention: invalid, or unknown
        if family.negative_covariance == "invalid":
            v[:] = np.nan
        cov[:] = np.nan
    if "velocity_valid" in get and not bool(get["velocity_valid"]):
        v[:] = np.nan
    if family.invalid_below is not None and (v <= family.invalid_below).any():
        v[:] = np.nan
    beams = padded(get["beams"]) if "beams" in get else np.full(N_BEAMS, np.nan)
    valid = np.isfinite(beams)
    if "beam_valid" in get:  # one flag per beam, or one for all
        flags = get["beam_valid"]
        valid &= (np.full(N_BEAMS, float(flags)) if flags.ndim == 0 else padded(flags)) == 1
    if "beam_covariance" in get:
        valid &= ~(padded(get["beam_covariance"]) < 0)
    if "beam_range" in get:
        valid &= ~(padded(get["beam_range"]) < 0)
    if "coordinate_mode" in get and int(get["coordinate_mode"]) != DS_BEAM_COORDINATES:
        valid[:] = False
    if "beams" in get and "coordinate_mode" in get and int(np.count_nonzero(valid)) < MIN_BEAMS:
        v[:] = np.nan
    units = padded(get["beam_units"]) if "beam_units" in get else np.full((N_BEAMS, 3), np.nan)
    altitude = float(get["altitude"]) if "altitude" in get else np.nan
    return {"v": v, "v_raw": get["velocity"] if "velocity" in get else np.full(3, np.nan), "beams": np.where(valid, beams, np.nan), "units": units, "cov": cov,
            "fom": float(get["fom"]) if "fom" in get else np.nan, "altitude": altitude if altitude >= 0 else np.nan}
