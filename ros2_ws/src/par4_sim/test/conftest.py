"""Fixtures of the par4_sim tests."""

import pytest

from par4_sim.testing import Probe


@pytest.fixture
def probe():
    p = Probe()
    yield p
    p.close()
