"""The ``nav`` group: how the navigator takes its samples (``dvlprob.nav.navigator``) and how far
behind the smoother runs (``dvlprob.nav.smoother``), and its check."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass
class NavConfig:
    """The navigator fed one sample at a time (``python -m dvlprob replay``, a vehicle)."""

    #: Samples up to this late [s] are put back in stamp order; later ones are dropped and
    #: counted (``Navigator.max_delay_s``). 0: the stamps arrive in order, as a log's tables do.
    max_delay_s: float = 0.0
    #: With ``ekf.smoother=rts``: the smoother's lag [s], a fixed-lag RTS smoother whose memory is
    #: the lag's epochs (``nav.smoother.FixedLagSmoother``); null: the whole mission at once
    #: (fixed-interval, its memory grows with the mission).
    smoother_lag_s: Optional[float] = None


def check(nav: NavConfig) -> None:
    """A delay window of 0 s or more and a positive smoother lag."""
    if nav.max_delay_s < 0:
        raise ValueError(f"nav.max_delay_s must be 0 or more [s], got {nav.max_delay_s}")
    if nav.smoother_lag_s is not None and not nav.smoother_lag_s > 0:
        raise ValueError(f"nav.smoother_lag_s must be positive [s] or null (the whole mission), got {nav.smoother_lag_s}")
