"""Fixtures of the fit tests."""

import pytest

from fit_toy_take import make_toy_take


@pytest.fixture
def toy_take(tmp_path):
    return make_toy_take(tmp_path / "take")
