"""The checks every conf group uses: a value among its allowed ones, a bound, a list of names.
Each raises a ValueError that names the config key, which the app turns into exit status 2."""

from __future__ import annotations

from typing import Any


def one_of(key: str, value: Any, allowed: tuple) -> None:
    """A ValueError naming ``key`` unless ``value`` is in ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{key}: unknown {value!r} (one of {', '.join(map(str, allowed))})")


def at_least(key: str, value: Any, low: float, strict: bool = False) -> None:
    """A ValueError naming ``key`` unless ``value >= low`` (``> low`` when ``strict``)."""
    if not (value > low if strict else value >= low):
        raise ValueError(f"{key} must be {'>' if strict else '>='} {low:g}; got {value!r}")


def check_beam_pitch(key: str, value: float) -> None:
    """A beam pitch of a Janus DVL lies in (0, 90) deg."""
    if not 0.0 < value < 90.0:
        raise ValueError(f"{key} must lie in (0, 90) deg; got {value!r}")


def names(key: str, values: list[str], allowed: tuple[str, ...]) -> None:
    """A list of names (``ekf.dvl_states``, ``ekf.aiding``, ...): each allowed, none twice."""
    unknown = [n for n in values if n not in allowed]
    if unknown:
        raise ValueError(f"{key}: unknown {', '.join(map(repr, unknown))} (one of {', '.join(allowed)})")
    if len(set(values)) != len(values):
        raise ValueError(f"{key}: {list(values)} names one twice")
