"""Shared fixtures: where the real-recording corpus is, and how tests that need it skip or fail.

The corpus lives at ``../shared/data`` relative to the repository (override with ``PDRKIT_CORPUS``).
When it is absent, tests that need it skip with a clear reason, except under ``CI=true`` where a
missing corpus is a failure.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _corpus_dir() -> Path:
    env = os.environ.get("PDRKIT_CORPUS")
    if env:
        return Path(env)
    for cand in (REPO.parent / "shared" / "data", REPO.parent.parent / "shared" / "data"):
        if cand.is_dir():
            return cand
    return REPO.parent / "shared" / "data"


CORPUS = _corpus_dir()


def _missing(msg: str):
    """Skip a test whose corpus data is absent; under CI=true that is a failure."""
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg)
    pytest.skip(msg)


def corpus_path(rel: str) -> Path:
    """Path of a corpus recording; skips (or fails under CI=true) when it is missing."""
    p = CORPUS / rel
    if not p.exists():
        _missing(f"corpus recording {rel} not found under {CORPUS} (set PDRKIT_CORPUS)")
    return p


def truth(rel: str) -> dict:
    """The ``<name>.truth.json`` sidecar of a corpus recording."""
    p = corpus_path(rel)
    return json.loads((p.parent / (p.name + ".truth.json")).read_text())


@pytest.fixture
def corpus():
    if not CORPUS.is_dir():
        _missing(f"corpus folder {CORPUS} not found (set PDRKIT_CORPUS)")
    return CORPUS
