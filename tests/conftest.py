import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
AKIT = Path(os.environ.get("DVLPROB_DATA", ROOT.parent / "shared" / "data" / "A-KIT"))


@pytest.fixture(scope="session")
def akit_root() -> Path:
    if not (AKIT / "Trajectory12").is_dir():
        pytest.skip(f"A-KIT data not found at {AKIT} (set DVLPROB_DATA)")
    return AKIT
