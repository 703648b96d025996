"""Fixtures of the batch tests: one fleet of generated recordings per session (read-only;
tests that change recordings copy it)."""

from __future__ import annotations

import pytest

from tests.batch.helpers import Fleet, write_fleet


@pytest.fixture(scope="session")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Fleet:
    return write_fleet(tmp_path_factory.mktemp("fleet"))
