"""Fixtures shared by the tests: synthetic subjects and small photo files."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from facesdk.synthetic import SyntheticSubject, synthetic_subject


@pytest.fixture(scope="session")
def subject() -> SyntheticSubject:
    """One synthetic subject with 1 px noise and known focal lengths."""
    return synthetic_subject(3)


@pytest.fixture
def marks_doc(subject: SyntheticSubject) -> dict[str, Any]:
    """A fresh, valid marks document (safe to modify)."""
    return copy.deepcopy(subject.marks)
