"""Shared test fixtures: where the shared real data lives."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("COVIS_SHARED_DATA", ROOT.parent / "shared" / "data"))


def data_required() -> bool:
    """Under ``CI=true`` the real recordings must be there: a missing folder is a failure."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``../shared/data``; the real recordings are read in place.

    Without the folder the data tests are skipped with a one-line reason (a fresh clone),
    except under ``CI=true``, where they fail.
    """
    if not SHARED_DATA.is_dir():
        reason = f"no shared data at {SHARED_DATA} (set COVIS_SHARED_DATA; see README)"
        if data_required():
            pytest.fail(f"{reason}; CI=true requires it", pytrace=False)
        pytest.skip(reason)
    return SHARED_DATA
