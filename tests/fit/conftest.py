"""Fixtures of the fit tests."""

import pytest

from fit_toy_take import make_toy_take


@pytest.fixture
def toy_take(tmp_path):
    return make_toy_take(tmp_path / "take")


@pytest.fixture(scope="module")
def scape():
    """The embedded default SCAPE model (skips when it is not built)."""
    from scapecap.body.model import DEFAULT_PATH, ScapeModel

    if not DEFAULT_PATH.is_file():
        pytest.skip("default model not built (make model)")
    return ScapeModel.load()
