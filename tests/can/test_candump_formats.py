"""``import-can --format candump`` reads both candump text formats (issue 18): the ``candump -L`` log
format and the screen format of ``candump -t a|z|d``. The frames are random (seeded) and written in
each format here; the reader must give back exactly the frames written (times to the µs the text holds)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipelines.can.logs import CanLogError, read_can_log_report

T0 = 1473062400.0  # 2016-09-05 08:00 UTC


def _frames(seed: int = 5, n: int = 40) -> tuple[np.ndarray, np.ndarray, list[bytes]]:
    rng = np.random.default_rng(seed)
    t = T0 + np.cumsum(rng.uniform(0.001, 0.05, n)).round(6)
    ids = rng.integers(0x0C000000, 0x1FFFFFFF, n)
    data = [bytes(rng.integers(0, 256, int(k)).tolist()) for k in rng.integers(0, 9, n)]
    return t, ids, data


def _check(frames, t, ids, data) -> None:  # type: ignore[no-untyped-def]
    assert len(frames) == len(t)
    np.testing.assert_allclose(frames.t_s, t, atol=2e-6)
    assert frames.can_id.tolist() == ids.tolist()
    assert [bytes(row[:k]) for row, k in zip(frames.data, frames.dlc, strict=True)] == data


def test_log_and_screen_formats_give_the_same_frames(tmp_path: Path) -> None:
    t, ids, data = _frames()
    log = tmp_path / "bus.log"
    log.write_text("".join(f"({x:.6f}) can0 {i:08X}#{d.hex().upper()}\n" for x, i, d in zip(t, ids, data, strict=True)))
    screen = tmp_path / "screen.log"
    screen.write_text(
        "".join(
            f"({x:.6f})  can0  {i:08X}   [{len(d)}]  {' '.join(f'{b:02X}' for b in d)}\n"
            for x, i, d in zip(t, ids, data, strict=True)
        )
        + "(1473062500.000000)  can0  123   [2]  01 02\n"  # an 11-bit frame: skipped and counted
    )
    f_log, _r_log = read_can_log_report(log, "candump")
    f_scr, r_scr = read_can_log_report(screen, "candump")
    _check(f_log, t, ids, data)
    _check(f_scr, t, ids, data)
    assert r_scr.counts["standard_id"] == 1 and r_scr.counts["kept"] == len(t) and r_scr.start_s is None


@pytest.mark.parametrize("mode", ["z", "d"])
def test_screen_format_with_relative_times_starts_at_the_given_time(tmp_path: Path, mode: str) -> None:
    t, ids, data = _frames(seed=6)
    rel = t - t[0] if mode == "z" else np.diff(t, prepend=t[0])
    if mode == "d":
        rel[1] = 0.2  # a -t d log is recognised by its times going backwards somewhere
        t = t[0] + np.cumsum(rel)
    p = tmp_path / f"rel-{mode}.log"
    p.write_text(
        "".join(
            f"({x:010.6f})  can0  {i:08X}   [{len(d)}]  {' '.join(f'{b:02X}' for b in d)}\n"
            for x, i, d in zip(rel, ids, data, strict=True)
        )
    )
    frames, report = read_can_log_report(p, "candump", start_s=float(t[0]))
    _check(frames, t, ids, data)
    assert report.start_s == float(t[0])
    with pytest.raises(CanLogError, match="relative times"):
        read_can_log_report(p, "candump")


def test_other_text_names_both_expected_formats(tmp_path: Path) -> None:
    p = tmp_path / "x.log"
    p.write_text("time,id,data\n1,2,3\n")
    with pytest.raises(CanLogError, match=r"not a candump log.*candump -L.*screen lines"):
        read_can_log_report(p, "candump")
    p.write_text("  can0  18FEF100   [8]  FF 00 32 7D 00 00 00 00\n")  # plain `candump can0`: no times
    with pytest.raises(CanLogError, match="no timestamps"):
        read_can_log_report(p, "candump")
