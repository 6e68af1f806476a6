"""What each heactv FMU offers: the table in the README is generated from here.

``python -m heactv.fmus.catalog`` prints the Markdown table; ``tests/test_readme.py``
checks that the README holds exactly this table.
"""
from __future__ import annotations

import importlib

from .build import SHIMS

__all__ = ["model_classes", "markdown_table"]


def model_classes() -> dict[str, type]:
    """``{fmu name: Subsystem class}`` for every registered shim."""
    out = {}
    for name, shim in SHIMS.items():
        module = importlib.import_module(f"heactv.fmus.{shim.removesuffix('.py')}")
        slaves = [obj for obj in vars(module).values()
                  if isinstance(obj, type) and getattr(obj, "model_class", None) is not None
                  and obj.__module__ == module.__name__]
        out[name] = slaves[0].model_class
    return out


def _signals(signals) -> str:
    return ", ".join(f"`{s.name}` [{s.unit}]" for s in signals) or "-"


def markdown_table() -> str:
    """Markdown table: FMU, inputs, outputs, parameters (name [unit])."""
    rows = ["| FMU | inputs | outputs | parameters |", "|---|---|---|---|"]
    for name, cls in model_classes().items():
        params = ", ".join(f"`{i.name}` [{i.unit}]" for i in cls.params_class.info())
        rows.append(f"| `{name}` | {_signals(cls.inputs)} | {_signals(cls.outputs)} | {params} |")
    return "\n".join(rows)


if __name__ == "__main__":  # pragma: no cover
    print(markdown_table())
