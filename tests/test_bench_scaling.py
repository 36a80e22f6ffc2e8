"""benchmarks.bench_scaling on tiny sizes: every sweep yields its points, the table and the
log-log plots are written, and the memory probe sees an allocation (no wall-clock assertions)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from benchmarks import bench_scaling


@pytest.mark.slow
def test_every_sweep_runs_on_tiny_sizes(tmp_path, capsys, monkeypatch):
    """One tiny run of ``main``: its table and plots, and the points it measured (caught on the
    way, so the sweeps run once)."""
    caught: list[list[bench_scaling.Point]] = []
    real_run = bench_scaling.run

    def run_and_keep(*args, **kwargs):
        pts = real_run(*args, **kwargs)
        caught.append(pts)
        return pts

    monkeypatch.setattr(bench_scaling, "run", run_and_keep)
    assert bench_scaling.main(["--tiny", "--plots", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for sweep in bench_scaling.SWEEPS:
        assert f"| {sweep} |" in out, sweep
    assert "time ~ work^a" in out
    for name in ("scaling_time.png", "scaling_memory.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # every series has one point a size
    (pts,) = caught
    sizes = bench_scaling.tiny()
    by = {(p.sweep, p.series, p.work) for p in pts}
    assert len(by) == len(pts)
    assert {"photometric vs pixels", "photometric vs lights", "integrate vs pixels"} <= {p.sweep for p in pts}
    assert all(p.seconds > 0 and p.peak_mb >= 0 for p in pts if not p.note)
    assert len({p.work for p in pts if p.sweep == "photometric vs lights"}) == len(sizes.lights)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the memory probe reads /proc")
def test_peak_memory_sees_an_allocation():
    def allocate() -> float:
        a = np.ones(40 * 2**20 // 8)  # 40 MB, touched
        return float(a.sum())

    _, mb, _ = bench_scaling.measure(allocate)
    assert 35 < mb < 200  # the 40 MB array, plus little else
    _, mb0, _ = bench_scaling.measure(lambda: 1 + 1)
    assert mb0 < 10


def test_guard_skips_points_predicted_beyond_the_cap():
    g = bench_scaling._Guard(10.0)
    g.record("s", 1.0, 2.0)
    assert g.skip("s", 2.0) == ""  # 2 * 2^1.5 = 5.7 s
    assert "skipped" in g.skip("s", 4.0)  # 2 * 4^1.5 = 16 s
    g.record("s", 2.0, 4.0)  # linear so far: 4 * 2 = 8 s is allowed
    assert g.skip("s", 4.0) == "" and math.isclose(g.predict("s", 4.0), 8.0)
    assert math.isclose(bench_scaling.exponents(
        [bench_scaling.Point("x", w, "", "ours", 3.0 * w**2, 0.0) for w in (1.0, 2.0, 4.0)])[("x", "ours")], 2.0)
