"""Observers and run statistics.

:class:`CsvObserver` writes results incrementally: the header first (``time`` then one
column per recorded variable, named ``component.variable``), one row per communication
point, flushed every ``flush_every`` rows and always at close (also after a failure),
so the file is valid CSV holding every completed step whatever happens.
"""
from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

__all__ = ["CsvObserver", "MemoryObserver", "RunResult", "read_csv"]


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, bool):
        return "1" if v else "0"
    return str(v)


class CsvObserver:
    """Incremental CSV writer."""

    def __init__(self, path: str | os.PathLike, columns: Sequence[str], flush_every: int = 1):
        self.path = Path(path)
        if self.path.parent and not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = ["time", *columns]
        self.flush_every = max(1, int(flush_every))
        self._f: io.TextIOWrapper | None = open(self.path, "w", newline="", encoding="utf-8")
        self._w = csv.writer(self._f)
        self._w.writerow(self.columns)
        self._f.flush()
        self._pending = 0
        self.rows = 0

    def write(self, t: float, values: Sequence[Any]) -> None:
        if self._f is None:
            return
        self._w.writerow([_fmt(t), *(_fmt(v) for v in values)])
        self.rows += 1
        self._pending += 1
        if self._pending >= self.flush_every:
            self._f.flush()
            self._pending = 0

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            self._f.close()
            self._f = None


class MemoryObserver:
    """Keeps rows in memory (``times``, ``rows``); :meth:`column` returns one variable."""

    def __init__(self, columns: Sequence[str]):
        self.columns = ["time", *columns]
        self.times: list[float] = []
        self.rows: list[list[float]] = []

    def write(self, t: float, values: Sequence[Any]) -> None:
        self.times.append(t)
        self.rows.append(list(values))

    def column(self, name: str):
        import numpy as np
        if name == "time":
            return np.array(self.times)
        i = self.columns.index(name) - 1
        return np.array([r[i] for r in self.rows], dtype=float)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


@dataclass
class RunResult:
    """What a run returns (also on failure, via :attr:`SimulationError.result`)."""
    status: str = "not started"    # "completed", "stopped" (condition met), "failed", "interrupted"
    reason: str = ""
    steps: int = 0                 # base communication steps completed
    start_time: float = 0.0
    end_time: float = 0.0
    wall_time_s: float = 0.0
    #: wall time spent in fmi2DoStep per component [s]
    dostep_time_s: dict[str, float] = field(default_factory=dict)
    #: number of fmi2DoStep calls per component (including loop iterations)
    dosteps: dict[str, int] = field(default_factory=dict)
    loop_iterations: int = 0
    csv_path: Path | None = None
    columns: list[str] = field(default_factory=list)
    memory: MemoryObserver | None = None
    warnings: list[str] = field(default_factory=list)

    def column(self, name: str):
        """A recorded column as a numpy array (needs ``keep_in_memory=True``)."""
        if self.memory is None:
            raise ValueError("the results were not kept in memory; read the CSV with read_csv")
        return self.memory.column(name)


def read_csv(path: str | os.PathLike) -> dict[str, "Any"]:
    """Read a result CSV into ``{column: numpy array}``."""
    import numpy as np
    with open(path, newline="", encoding="utf-8") as f:
        r = csv.reader(f)
        header = next(r)
        rows = [row for row in r if row]
    data = np.array([[float(x) for x in row] for row in rows], dtype=float).reshape(len(rows), len(header))
    return {h: data[:, i] for i, h in enumerate(header)}
