"""A seeded fuzz of the raw readers: mutated copies of every raw file go through ``camoptics raw
info`` in-process, and none may end in a traceback (issue 14: "7 of 1,100 fuzzed KDCs give a
traceback in the Python tag parser").

Each mutation (seeded, so a failure is reproduced by its index) changes 1-8 bytes, most of them
in the first 4 KiB where the TIFF header, the IFDs and their tag values are, the rest anywhere
(tile and strip data), or truncates the file. Every run must end with exit status 0 (then its
``--json`` parses) or 2 with one ``camoptics: error:`` line; never 70 (a bug) or an exception.

The files: a DNG written here (so the test runs without ../shared/data) and every raw file in
../shared/data/raw. ``CAMOPTICS_FUZZ_MUTATIONS=N`` sets the mutations per file (default below,
chosen so the whole test costs ~30 s of CPU); Blackmagic.dng's lossy-JPEG tiles cost LibRaw ~0.3 s
a decode whenever a mutation sends the file to LibRaw, so beyond its first :data:`FULL_DECODES`
mutations it runs with a pixel limit below its size: the header, IFD and tag parsing (where the
tracebacks were) still run, the tile decoding does not.
"""

from __future__ import annotations

import json
import os
import random
from pathlib import Path

import numpy as np
import pytest

from tests.badinput import corpus as C  # noqa: N812
from tests.conftest import SHARED_DATA

#: Mutations per file in CI; CAMOPTICS_FUZZ_MUTATIONS overrides.
DEFAULT_MUTATIONS = {"written.dng": 200, "RAW_KODAK_DC50.KDC": 300, "colorchart.dng": 200,
                     "Nikon_uncompressed.nef": 200, "Blackmagic.dng": 200}  # fmt: skip
#: Blackmagic.dng mutations decoded in full; the others stop after the header (see the module doc).
FULL_DECODES = 20


def _files(tmp: Path) -> list[Path]:
    written = C.write_dng(tmp / "written.dng", np.random.default_rng(7).integers(300, 4000, (48, 64)))
    shared = sorted(p for p in (SHARED_DATA / "raw").glob("*/*") if p.suffix.lower() in (".dng", ".kdc", ".nef"))
    return [written, *shared]


def _mutate(data: bytes, rng: random.Random) -> bytes:
    if rng.random() < 0.1:  # truncated
        return data[: rng.randrange(8, len(data))]
    d = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        pos = rng.randrange(min(len(d), 4096)) if rng.random() < 0.8 else rng.randrange(len(d))
        d[pos] = rng.randrange(256)
    return bytes(d)


@pytest.mark.slow
def test_fuzzed_raw_files_never_end_in_a_traceback(tmp_path, run_cli):
    files = _files(tmp_path)
    if len(files) == 1:
        pytest.skip(f"only the written DNG: no raw files in {SHARED_DATA / 'raw'} (a fresh clone has none)")
    override = os.environ.get("CAMOPTICS_FUZZ_MUTATIONS")
    outcomes: dict[str, dict[int, int]] = {}
    for src in files:
        data = src.read_bytes()
        n = int(override) if override else DEFAULT_MUTATIONS.get(src.name, 200)
        rng = random.Random(f"{src.name}:14")
        counts = outcomes.setdefault(src.name, {})
        for i in range(n):
            m = tmp_path / f"m{i % 2}{src.suffix}"
            m.write_bytes(_mutate(data, rng))
            header_only = src.name == "Blackmagic.dng" and i >= FULL_DECODES
            args = ["raw", "info", m, "--json", *(["--max-pixels", "1M"] if header_only else [])]
            code, out, err = run_cli(*args)
            assert code in (0, 2), f"{src.name} mutation {i}: exit {code}\n{err}"
            assert "Traceback" not in err and "internal error" not in err, f"{src.name} mutation {i}\n{err}"
            if code == 0:
                json.loads(out)
            else:
                assert [ln for ln in err.splitlines() if ln.startswith("camoptics: error:")], err
            counts[code] = counts.get(code, 0) + 1
    # each file was both read and refused by some mutations: the fuzz reached past the header
    for name, counts in outcomes.items():
        assert counts.get(2, 0) > 0, (name, counts)
