"""The environment a non-Python host (a C or C++ master) needs to load heactv's FMUs.

heactv's FMUs are pythonfmu 0.7.0 FMUs: the binary embeds no interpreter.  Loaded by a
Python host (fmpy, libcosimpy in Python) it runs in that host's interpreter and needs
nothing.  Loaded by a process without Python (a C host that dlopens the binary, libcosim's
``cosim`` CLI, ecos' ``proxyfmu`` children) it starts an interpreter from the shared
libpython, and that interpreter needs, on this machine:

``LD_PRELOAD``
    the shared libpython this environment runs on; without it ``dlopen`` of the FMU
    fails with ``undefined symbol: _Py_NoneStruct``.
``PYTHONHOME``
    ``sys.base_prefix``, the installation that libpython belongs to; without it the
    embedded interpreter looks for ``python3`` on ``PATH`` to locate its standard
    library and may pick another installation's (``No module named '_struct'``).
``PYTHONPATH``
    the site-packages of this environment (a virtual environment's own: the embedded
    interpreter does not know about the venv and sees only the base installation's),
    where numpy, scipy, pythonfmu and filterpy live.  The FMUs do not import ``heactv``
    (each carries its code as ``heactv_<hash>`` in its resources).

:func:`host_environment` gives the values, :func:`shell_lines` the ``export`` lines that
``heactv fmu-env`` prints (``eval "$(heactv fmu-env)"`` in a POSIX shell).
"""
from __future__ import annotations

import os
import re
import shlex
import site
import sys
import sysconfig
from pathlib import Path

from ..components.errors import HeactvError

__all__ = ["host_environment", "shell_lines", "libpython"]

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def libpython() -> Path:
    """The shared libpython of the running interpreter.

    Raises
    ------
    HeactvError
        If this Python has no shared libpython (built without ``--enable-shared``): a
        non-Python host cannot load pythonfmu FMUs with it.
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    names = [sysconfig.get_config_var(k) for k in ("INSTSONAME", "LDLIBRARY")]
    for name in names:  # INSTSONAME: libpython3.X.so.1.0; LDLIBRARY may be a static .a
        if name and (".so" in name or name.endswith(".dylib")) and (Path(libdir) / name).is_file():
            return Path(libdir) / name
    raise HeactvError(f"this Python ({sys.executable}) has no shared libpython in {libdir or '?'} "
                      f"(looked for {', '.join(n for n in names if n) or 'nothing'}): a non-Python host "
                      f"cannot load pythonfmu FMUs with it; use a Python built with --enable-shared")


def _site_packages() -> list[str]:
    """This environment's site-packages folders, in ``sys.path`` order, without the base
    installation's (the embedded interpreter adds those itself from ``PYTHONHOME``)."""
    candidates = [*site.getsitepackages(), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    if site.ENABLE_USER_SITE and site.getusersitepackages() in sys.path:
        candidates.append(site.getusersitepackages())
    base = {os.path.realpath(p) for p in _base_site_packages()}
    out: list[str] = []
    for p in candidates:
        if p not in out and Path(p).is_dir() and os.path.realpath(p) not in base:
            out.append(p)
    order = {os.path.realpath(p): i for i, p in enumerate(sys.path)}
    return sorted(out, key=lambda p: order.get(os.path.realpath(p), len(order)))


def _base_site_packages() -> list[str]:
    """site-packages of the base installation (what ``PYTHONHOME`` alone gives)."""
    return [sysconfig.get_paths(vars={"base": sys.base_prefix, "platbase": sys.base_prefix})[k]
            for k in ("purelib", "platlib")]


def host_environment() -> dict[str, str]:
    """Every environment variable a non-Python host needs to load heactv's (pythonfmu) FMUs
    with this Python: ``LD_PRELOAD``, ``PYTHONHOME`` and, in a virtual environment (or with
    user site-packages), ``PYTHONPATH``.  Values are plain strings, in that order.

    Raises
    ------
    HeactvError
        If this Python has no shared libpython.
    """
    env = {"LD_PRELOAD": str(libpython()), "PYTHONHOME": sys.base_prefix}
    paths = _site_packages()
    if paths:
        env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def shell_lines(env: dict[str, str]) -> list[str]:
    """``export NAME=value`` lines for a POSIX shell, values quoted with :func:`shlex.quote`.

    Raises
    ------
    ValueError
        If a name is not a valid shell variable name.
    """
    lines = []
    for name, value in env.items():
        if not _NAME.match(name):
            raise ValueError(f"not a shell variable name: {name!r}")
        lines.append(f"export {name}={shlex.quote(str(value))}")
    return lines
