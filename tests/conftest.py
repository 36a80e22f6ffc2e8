"""Shared fixtures: the real public data in ../shared/data, skipped with a reason when absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The shared data folder; CAMOPTICS_SHARED_DATA overrides the default ../shared/data.
SHARED_DATA = Path(os.environ.get("CAMOPTICS_SHARED_DATA", ROOT.parent / "shared" / "data"))


def shared_path(*parts: str) -> Path:
    """Path below ../shared/data, or skip the calling test with the reason."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared data not available: {p} (a fresh clone has no ../shared/data)")
    return p


@pytest.fixture
def shared_data():
    """The :func:`shared_path` helper as a fixture: ``shared_data("calib", "...")``."""
    return shared_path


@pytest.fixture
def run_cli(capsys):
    """Run the ``camoptics`` command line in-process: ``code, stdout, stderr = run_cli("lens", ...)``."""

    def run(*args: str) -> tuple[int, str, str]:
        from camoptics.cli import main

        with pytest.raises(SystemExit) as exc:
            main([str(a) for a in args])
        captured = capsys.readouterr()
        code = exc.value.code
        return (0 if code is None else int(code)), captured.out, captured.err

    return run


#: The repository's data/ folder: what the project generates itself, never written by a test.
_DATA = ROOT / "data"
_DATA_KEY = pytest.StashKey[dict[str, tuple[int, int]]]()


def _data_listing() -> dict[str, tuple[int, int]]:
    """Every path below data/ with its size and modification time (ns)."""
    if not _DATA.is_dir():
        return {}
    out = {}
    for p in _DATA.rglob("*"):
        st = p.lstat()
        out[str(p.relative_to(_DATA))] = (st.st_size if p.is_file() else 0, st.st_mtime_ns if p.is_file() else 0)
    return out


def pytest_sessionstart(session: pytest.Session) -> None:
    session.config.stash[_DATA_KEY] = _data_listing()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the run when a test added, removed or changed anything below data/ (DESIGN: tests
    never write into data/; the corner cache beside the bundled images did once)."""
    before = session.config.stash.get(_DATA_KEY, None)
    if before is None:
        return
    after = _data_listing()
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    if changed:
        shown = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5 else "")
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        msg = f"tests changed the repository's data/ folder (expected it untouched): {shown}"
        if reporter is not None:
            reporter.ensure_newline()
            reporter.write_line(msg, red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
