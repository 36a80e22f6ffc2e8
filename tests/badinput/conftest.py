"""The corpus of valid inputs (made once per session) for the bad-input suite."""

from __future__ import annotations

import pytest

from tests.badinput import corpus as C  # noqa: N812


@pytest.fixture(scope="session")
def good(tmp_path_factory):
    """kind -> path of a valid input (tests/badinput/corpus.py); the response curve and the
    vignetting model are fitted here once."""
    root = tmp_path_factory.mktemp("badinput-corpus")
    files = C.build(root / "good")
    files.update(C.build_slow(root / "good", files))
    return files
