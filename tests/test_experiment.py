"""The typed experiment: carried by the SSP annotation, checked attribute by attribute, and run by
every command unless told otherwise (docs/ssp.md, docs/architecture.md "The engine")."""
from __future__ import annotations

import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from heactv.system.engine.description import Experiment
from heactv.system.engine.errors import SystemDescriptionError, UsageError
from heactv.system.engine.run import RunOptions, make_master, run
from heactv.system.engine.ssp import SSD_NAME, export_ssp, read_ssp

from oscillator.fixtures import oscillator_system, test_fmus  # noqa: F401

CLI = [sys.executable, "-c", "import sys; from heactv.system.cli import main; sys.exit(main(sys.argv[1:]))"]


def test_the_export_carries_the_whole_experiment(test_fmus, tmp_path):
    s = oscillator_system(test_fmus, stop=1.0, step=0.01)
    s.experiment = s.experiment.replace(algorithm="gauss-seidel", output_sampling="after-step",
                                        stop_condition="m1.x <= 0.5", iterate_loops=True)
    back = read_ssp(export_ssp(s, tmp_path / "osc.ssp")).experiment
    assert back == s.experiment
    # and the default (Jacobi, consistent, no loop iteration) round-trips as itself
    plain = oscillator_system(test_fmus, stop=1.0, step=0.01)
    assert read_ssp(export_ssp(plain, tmp_path / "plain.ssp")).experiment == plain.experiment


def test_run_uses_the_systems_own_experiment(test_fmus, tmp_path):
    s = oscillator_system(test_fmus, stop=0.5, step=0.01)
    s.experiment = s.experiment.replace(algorithm="gauss-seidel")
    m = make_master(s)
    assert (m.algorithm, m.h, m.stop) == ("gauss-seidel", 0.01, 0.5)
    own = run(s, options=RunOptions(record=["m1.x"]))
    jac = run(s, s.experiment.replace(algorithm="jacobi"), RunOptions(record=["m1.x"]))
    # Gauss-Seidel and Jacobi differ at O(h) on the coupled oscillators: the choice reached the loop
    assert 1e-6 < np.max(np.abs(own.column("m1.x") - jac.column("m1.x"))) < 1e-1
    with pytest.raises(UsageError, match="no step size"):
        make_master(s, Experiment(stop_time=1.0))


def test_the_api_refuses_what_the_cli_refuses(test_fmus):
    """A fixed-step run shorter than one step (it would make no step and say "completed") and a
    record name given twice (one column) are the engine's rules, not only the CLI's."""
    s = oscillator_system(test_fmus, stop=0.5, step=0.01)
    with pytest.raises(UsageError, match=r"stop - start = 1e-12 s is shorter than one step \(0.01 s\)"):
        run(s, s.experiment.replace(stop_time=1e-12))
    # the adaptive step has no fixed step to be shorter than
    Experiment(stop_time=1e-3, step=0.01, algorithm="adaptive").check()
    res = run(s, options=RunOptions(record=["m1.x", "m2.x", "m1.x"]))
    assert list(res.columns) == ["time", "m1.x", "m2.x"]


def _with_annotation(src, dst, attrs: str):
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for n in zi.namelist():
            data = zi.read(n)
            if n == SSD_NAME:
                text = data.decode()
                start = text.index("<heactv:Experiment")
                end = text.index("/>", start) + 2
                ns = 'xmlns:heactv="https://heactv.example.org/ssp-annotations"'
                data = (text[:start] + f'<heactv:Experiment {ns} {attrs}/>' + text[end:]).encode()
            zo.writestr(n, data)
    return dst


@pytest.mark.parametrize("attrs,message", [
    ('step="abc"', r"step='abc' is not a finite number"),
    ('step="5e-324"', r"step size 5e-324 s makes inf steps"),
    ('step="0.01" iterateLoops="maybe"', r"iterateLoops='maybe' is not true or false"),
    ('step="0.01" algorithm="rk4"', r"algorithm='rk4' is not jacobi or gauss-seidel or adaptive"),
    ('step="0.01" outputSampling="later"', r"outputSampling='later' is not consistent or after-step"),
    ('step="0.01" stepp="0.01"', r"unknown attribute 'stepp'"),
    ('step="2.0"', r"stop - start = 1.0 s is shorter than one step \(2.0 s\)"),
])
def test_bad_annotation_attributes_are_named_with_file_and_line(test_fmus, tmp_path, attrs, message):
    good = export_ssp(oscillator_system(test_fmus, stop=1.0, step=0.01), tmp_path / "osc.ssp")
    bad = _with_annotation(good, tmp_path / "bad.ssp", attrs)
    with pytest.raises(SystemDescriptionError, match=rf"bad\.ssp!SystemStructure\.ssd(:\d+)?: .*({message})"):
        read_ssp(bad)
    proc = subprocess.run([*CLI, "run", str(bad), "--out", str(tmp_path / "r.csv")], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "r.csv").exists()


def test_cli_output_sampling_reaches_the_master(test_fmus, tmp_path):
    """`heactv run --output-sampling after-step` gives libcosim's semantics: the oscillators'
    after-step Jacobi run differs from the consistent one (one extra step of delay on the coupling)."""
    ssp = export_ssp(oscillator_system(test_fmus, stop=0.5, step=0.01), tmp_path / "osc.ssp")
    outs = {}
    for sampling in ("consistent", "after-step"):
        out = tmp_path / f"{sampling}.csv"
        proc = subprocess.run([*CLI, "run", str(ssp), "--output-sampling", sampling, "--out", str(out),
                               "--summary-json", str(tmp_path / f"{sampling}.json"), "--quiet"],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        outs[sampling] = np.loadtxt(out, delimiter=",", skiprows=1)
    d = np.max(np.abs(outs["consistent"] - outs["after-step"]))
    assert d > 1e-6, d
    api = run(read_ssp(ssp), read_ssp(ssp).experiment.replace(output_sampling="after-step"))
    np.testing.assert_array_equal(outs["after-step"][:, 1:], np.column_stack(
        [api.column(c) for c in api.columns[1:]]))
    assert json.loads((tmp_path / "after-step.json").read_text())["status"] == "completed"
