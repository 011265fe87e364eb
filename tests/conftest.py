"""Shared fixtures. Randomness is always seeded: every test that draws uses ``rng``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="session")
def robot():
    from toolkit.robot import IRB140

    return IRB140()


@pytest.fixture
def rng():
    return np.random.default_rng(20171001)


@pytest.fixture(scope="session")
def real_data_dir() -> Path:
    """The real Bologna recordings, from ``$SLOSH_REAL_DATA``; tests skip when absent."""
    d = os.environ.get("SLOSH_REAL_DATA")
    if not d or not Path(d).is_dir():
        pytest.skip("real recordings not available (set SLOSH_REAL_DATA to their folder)")
    return Path(d)
