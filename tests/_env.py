"""What the tests know of their surroundings: the checkout, and whether this is CI."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NoReturn

import pytest

REPO = Path(__file__).resolve().parent.parent
IN_CI = os.environ.get("CI") == "true"


def require(reason: str) -> NoReturn:
    """A prerequisite is missing: fail under CI (``.ci/run`` provides it), else skip."""
    if IN_CI:
        pytest.fail(f"{reason} (CI=true: required)")
    pytest.skip(reason)
