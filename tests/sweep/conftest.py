"""The tiny give_way grid (tests/sweep/tiny_give_way.toml): the real stages end to end in seconds."""

from pathlib import Path

import pytest

TINY = Path(__file__).with_name("tiny_give_way.toml")


@pytest.fixture(scope="session")
def tiny_profile_file() -> Path:
    return TINY
