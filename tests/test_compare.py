"""``heactv compare``: loops found before running, the difference table, the overlay plots.

Short runs (``--stop-time`` 1 s, 0.5 s) of the default scenario: the quasi-static plenum swap (an
algebraic loop: refused without ``--iterate-loops``, iterated with it) and an identical copy
of the plenum FMU (every difference exactly 0).
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil

import numpy as np
import pytest

from heactv.fmus.build import ensure_fmus
from heactv.system.cli import main
from heactv.system.studies.compare import (REL_FLOOR_FRACTION, difference_table, signal_differences)


def run_main(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def read_numpy(path):
    """A result CSV with the csv module and numpy only (not heactv's reader)."""
    with open(path, newline="") as f:
        header = next(csv.reader(f))
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


@pytest.fixture(scope="module")
def fmus():
    return ensure_fmus(("plenum", "plenum_qs"))


@pytest.fixture(scope="module")
def qs_compare(fmus, tmp_path_factory):
    """The plenum_qs swap with --iterate-loops, 1 s."""
    out = tmp_path_factory.mktemp("compare_qs")
    code, stdout, stderr = run_main(["compare", "--replace", f"plenum={fmus['plenum_qs']}", "--iterate-loops",
                                     "--stop-time", "1", "--out", out])
    return code, stdout, stderr, out


def test_loop_refused_before_anything_runs(fmus, tmp_path):
    out = tmp_path / "c"
    code, stdout, stderr = run_main(["compare", "--replace", f"plenum={fmus['plenum_qs']}",
                                     "--stop-time", "1", "--out", out])
    assert code == 2, (stdout, stderr)
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    for needle in ("plenum.F_lift", "vehicle.F_lift", "plenum.plate_gap_rate", "--iterate-loops"):
        assert needle in lines[0]
    assert "iterate_loops=" not in stderr and "Traceback" not in stderr
    assert not (out / "baseline.csv").exists() and not (out / "swapped.csv").exists()
    assert stdout == ""


def test_loop_iterated_with_the_flag(qs_compare):
    code, stdout, stderr, out = qs_compare
    assert code == 0, stderr
    assert "iterating the algebraic loop" in stderr and "--iterate-loops" in stderr
    assert "plenum.F_lift" in stderr
    report = json.loads((out / "compare.json").read_text())
    assert report["status"] == {"baseline": "completed", "swapped": "completed"}
    assert report["loops"]["baseline"] == [] and len(report["loops"]["swapped"]) == 1
    for k in ("summaries", "difference", "signals", "comparison"):
        assert k in report
    assert report["summaries"]["swapped"]["duration_s"] == pytest.approx(1.0)
    for f in ("baseline.csv", "swapped.csv", "compare_time.png", "compare_distance.png"):
        assert (out / f).is_file()


def test_difference_table_against_numpy(qs_compare):
    code, stdout, _, out = qs_compare
    ha, a = read_numpy(out / "baseline.csv")
    hb, b = read_numpy(out / "swapped.csv")
    assert np.array_equal(a[:, 0], b[:, 0])  # same step, same stop: the grid is the common one
    t = a[:, 0]
    expected = {}
    for i, name in enumerate(ha):
        if name == "time" or name not in hb:
            continue
        x, y = a[:, i], b[:, hb.index(name)]
        d = np.abs(y - x)
        floor = REL_FLOOR_FRACTION * (x.max() - x.min())
        den = np.maximum.reduce([np.abs(x), np.abs(y), np.full_like(x, floor)])
        rel = np.array([di / de if de > 0 else 0.0 for di, de in zip(d, den)])
        expected[name] = {"max_abs": d.max(), "t_max_abs": t[np.argmax(d)], "max_rel": rel.max(),
                          "t_max_rel": t[np.argmax(rel)], "rms": np.sqrt(np.mean((y - x) ** 2))}
    rows = json.loads((out / "compare.json").read_text())["signals"]
    assert [r["signal"] for r in rows] == sorted(expected, key=lambda n: (-expected[n]["max_rel"],
                                                                          -expected[n]["max_abs"], ha.index(n)))
    assert len(rows) == len(expected) > 100  # all rows in the JSON
    for r in rows:
        e = expected[r["signal"]]
        for k in ("max_abs", "max_rel", "rms"):
            assert r[k] == pytest.approx(e[k], rel=1e-12, abs=0), (r["signal"], k)
        if e["max_abs"] > 0:
            assert r["t_max_abs"] == e["t_max_abs"] and r["t_max_rel"] == e["t_max_rel"]
        else:
            assert r["t_max_abs"] is None and r["t_max_rel"] is None
    assert rows[0]["max_rel"] > 0  # the swap changes something
    # the terminal shows the first 20 rows, in the same order
    printed = [ln.split()[0] for ln in stdout.split("signal ", 1)[1].splitlines()[1:21]]
    assert printed == [r["signal"] for r in rows[:20]]
    assert "overlap t = 0 .. 1 s" in stdout


def test_top_rows():
    rows, _ = signal_differences({"time": np.arange(3.0), "a.y": np.zeros(3), "b.y": np.ones(3)},
                                 {"time": np.arange(3.0), "a.y": np.array([0, 1.0, 0]), "b.y": np.ones(3)})
    assert [r["signal"] for r in rows] == ["a.y", "b.y"]
    assert rows[0]["max_rel"] == 1.0 and rows[0]["t_max_abs"] == 1.0
    assert len(difference_table(rows, 1).splitlines()) == 2
    assert len(difference_table(rows, 0).splitlines()) == 3


def test_runs_of_different_length_compared_on_the_overlap():
    ta, tb = np.linspace(0, 2, 21), np.linspace(0, 1.5, 31)  # different stop and step
    base = {"time": ta, "s.y": np.sin(ta), "s.only_base": ta}
    swap = {"time": tb, "s.y": np.sin(tb) + 0.01 * tb}
    rows, info = signal_differences(base, swap)
    assert info["overlap_s"] == [0.0, 1.5] and info["interpolated"]
    assert info["points"] == 16 and info["only_baseline"] == ["s.only_base"]
    grid = ta[ta <= 1.5]
    d = np.interp(grid, tb, swap["s.y"]) - np.sin(grid)
    (r,) = rows
    assert r["max_abs"] == pytest.approx(np.abs(d).max(), rel=1e-12)
    assert r["t_max_abs"] == pytest.approx(1.5)
    assert r["rms"] == pytest.approx(np.sqrt(np.mean(d * d)), rel=1e-12)


def test_swapped_curves_dashed_with_a_difference_panel(qs_compare):
    import matplotlib.pyplot as plt

    from heactv.system.engine.results import read_csv
    from heactv.system.studies.compare import align
    from heactv.system.vehicle.plots import make_figures, plot_groups
    out = qs_compare[3]
    data = {"baseline": read_csv(out / "baseline.csv"), "swapped": read_csv(out / "swapped.csv")}
    grid, a, b, _ = align(data["baseline"], data["swapped"])
    delta = {"time": grid, **{c: b[c] - a[c] for c in a}}
    figs = make_figures(data, difference=delta, difference_label="swapped - baseline")
    assert [k for k, _ in figs] == ["time", "distance"]
    groups = plot_groups(list(data["baseline"]))
    try:
        fig = figs[0][1]
        axes = fig.axes
        assert len(axes) == 2 * len(groups)  # an overlay and a difference panel per group
        for g, (title, unit, cols) in enumerate(groups):
            lines = {ln.get_label(): ln for ln in axes[2 * g].get_lines()}
            for c in cols:
                base, swapped = lines[f"{c} (baseline)"], lines[f"{c} (swapped)"]
                assert base.get_linestyle() == "-" and swapped.get_linestyle() == "--"
                assert base.get_color() == swapped.get_color()
            diffs = {ln.get_label(): ln for ln in axes[2 * g + 1].get_lines()}
            for c in cols:
                np.testing.assert_array_equal(diffs[f"{c}: swapped - baseline"].get_ydata(), b[c] - a[c])
    finally:
        for _, f in figs:
            plt.close(f)


def test_identical_copy_gives_zero_differences(fmus, tmp_path):
    copy = tmp_path / "plenum_copy.fmu"
    shutil.copyfile(fmus["plenum"], copy)
    out = tmp_path / "c"
    code, stdout, stderr = run_main(["compare", "--replace", f"plenum={copy}", "--stop-time", "0.5",
                                     "--out", out])
    assert code == 0, stderr
    assert "iterating" not in stderr
    report = json.loads((out / "compare.json").read_text())
    assert len(report["signals"]) > 100
    for r in report["signals"]:
        assert (r["max_abs"], r["max_rel"], r["rms"]) == (0.0, 0.0, 0.0), r
        assert r["t_max_abs"] is None and r["t_max_rel"] is None
    for k, d in report["difference"].items():
        if k != "wall_time_s" and d is not None:
            assert d == 0, k
