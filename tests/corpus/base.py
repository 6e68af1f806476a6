"""The inputs the corpus, the output tests and the signal tests share: the default system
exported as a stored (not deflated) ``.ssp``, the same without its stop condition (for long
runs), and its plenum FMU; plus helpers to run the ``heactv`` console script in a child process
and to wait for what it writes."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from typing import Callable

ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
_MEMO: dict[str, tuple[Path, Path, Path]] = {}


def make_base(out: Path) -> tuple[Path, Path, Path]:
    """``(base.ssp, long.ssp, plenum.fmu)`` under ``out`` (made once per process)."""
    if "base" in _MEMO:
        return _MEMO["base"]
    from heactv.system.engine.ssp import export_ssp
    from heactv.system.vehicle.scenario import default_system
    out.mkdir(parents=True, exist_ok=True)
    deflated = export_ssp(default_system(), out / "default_deflated.ssp")
    base, long = out / "default.ssp", out / "long.ssp"
    with zipfile.ZipFile(deflated) as zi, zipfile.ZipFile(base, "w", zipfile.ZIP_STORED) as zo, \
            zipfile.ZipFile(long, "w", zipfile.ZIP_STORED) as zl:
        for n in zi.namelist():
            data = zi.read(n)
            zo.writestr(n, data)
            if n == "SystemStructure.ssd":
                data = re.sub(rb' stopCondition="[^"]*"', b"", data)
            zl.writestr(n, data)
    fmu = out / "plenum.fmu"
    fmu.write_bytes(zipfile.ZipFile(base).read("resources/plenum.fmu"))
    _MEMO["base"] = (base, long, fmu)
    return _MEMO["base"]


#: the ``heactv`` console script (console_main: exit through os._exit, as installed)
CONSOLE = "import sys; from heactv.system.entry import console_main; console_main()"


def spawn(argv: list[str], *, prelude: str = "", cwd: Path | None = None, env: dict | None = None,
          new_session: bool = False) -> subprocess.Popen:
    """``heactv ARGV`` in a child process; ``prelude``: Python run before the console script is
    imported (the tests' hooks)."""
    code = (prelude + "\n" if prelude else "") + CONSOLE
    return subprocess.Popen([sys.executable, "-c", code, *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd, env=env or ENV,
                            start_new_session=new_session)


def wait_for(cond: Callable[[], bool], proc: subprocess.Popen | None = None, timeout: float = 120.0,
             what: str = "") -> None:
    """Poll ``cond`` until true; fail if ``proc`` ends first or after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"the child ended (exit {proc.returncode}) before {what}:\n{err}\n{out}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def data_lines(path: Path) -> int:
    """Complete rows after the header of a CSV being written (0 when it does not exist)."""
    try:
        text = path.read_text()
    except OSError:
        return 0
    lines = text.split("\n")
    return max(0, len(lines) - 2)   # the header, and the (possibly empty) unfinished last line


def import_hook(module_prefix: str, marker: Path, *, wait_for_signal: bool) -> str:
    """Prelude code: when a module whose name starts with ``module_prefix`` is imported, write
    ``marker`` and wait there: until the process is signalled (``wait_for_signal``: polling the
    CLI's signal record, for a phase where the signal must not raise) or up to 60 s (a sleep the
    signal's handler interrupts by raising)."""
    return f"""
import sys, time
class _Hook:
    hit = False
    def find_spec(self, name, path=None, target=None):
        if _Hook.hit or not name.startswith({module_prefix!r}):
            return None
        _Hook.hit = True
        open({str(marker)!r}, "w").close()
        deadline = time.monotonic() + 60
        if {wait_for_signal!r}:
            cli = sys.modules["heactv.system.cli"]
            while cli.received_signal() is None and time.monotonic() < deadline:
                time.sleep(0.01)
        else:
            time.sleep(60)
        return None
sys.meta_path.insert(0, _Hook())
"""
