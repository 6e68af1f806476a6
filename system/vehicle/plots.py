"""The vehicle's plots of result columns: ``heactv plot`` and ``heactv compare``.

:data:`PLOT_GROUPS` names the panels (title, unit, columns); :func:`make_figures` draws them
against time and, when ``vehicle.x`` is recorded, against distance; :func:`plot_results`
writes the figures as PNG.  Several datasets overlay: each column keeps one colour, the
first dataset is drawn solid and the next ones dashed, dotted, ... so that a curve lying on
the first one does not hide it.  With ``difference`` every panel gets a difference panel
below it (e.g. swapped - baseline, drawn by ``heactv compare``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["PLOT_GROUPS", "LINESTYLES", "plot_groups", "make_figures", "plot_results"]

PLOT_GROUPS: list[tuple[str, str, list[str]]] = [
    ("speed", "m/s", ["vehicle.v", "controller.v_ref", "vehicle.v_track"]),
    ("slip", "1", ["vehicle.slip", "controller.slip_ref"]),
    ("sinkage", "m", ["vehicle.z"]),
    ("cushion pressure", "Pa", ["plenum.p_cushion"]),
    ("load ratio", "1", ["vehicle.load_ratio"]),
    ("power", "W", ["electrical.P_track_electric", "plenum.P_fan_electric", "propeller.P_electric",
                    "electrical.P_battery"]),
    ("state of charge", "1", ["electrical.soc"]),
]

#: line style of the 1st, 2nd, ... dataset (the first solid, the next dashed)
LINESTYLES: tuple[str, ...] = ("-", "--", ":", "-.")
#: panels of a system that is not the vehicle (no plot group applies): this many columns
MAX_FALLBACK = 8


def plot_groups(columns: Sequence[str], fallback: Sequence[str] | None = None
                ) -> list[tuple[str, str, list[str]]]:
    """The :data:`PLOT_GROUPS` with the columns present in ``columns`` (empty groups left out);
    for a system none applies to, one panel per column of ``fallback`` (default: the
    recorded columns in order), at most :data:`MAX_FALLBACK`."""
    present = set(columns)
    groups = [(t, u, [c for c in cols if c in present]) for t, u, cols in PLOT_GROUPS]
    groups = [g for g in groups if g[2]]
    if groups:
        return groups
    pick = [c for c in (fallback if fallback is not None else columns) if c != "time" and c in present]
    return [(c, "", [c]) for c in pick[:MAX_FALLBACK]]


def make_figures(datasets: Mapping[str, Mapping[str, Any]], *,
                 difference: Mapping[str, Any] | None = None, difference_label: str = "difference",
                 fallback: Sequence[str] | None = None) -> list[tuple[str, Any]]:
    """Matplotlib figures ``[("time", fig), ("distance", fig)]`` (distance only when the first
    dataset records ``vehicle.x``) of the groups whose columns the first dataset records.

    ``datasets``: ``{label: {column: array}}``, overlaid in order with :data:`LINESTYLES`.
    ``difference``: ``{column: array}`` on its own grid (with ``time`` and, for the distance
    figure, ``vehicle.x``): a panel below each group, labelled ``difference_label``.
    The caller closes the figures (``matplotlib.pyplot.close``).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    first = next(iter(datasets.values()))
    groups = plot_groups(list(first), fallback)
    xkinds = [("time", "time", "time [s]")]
    if "vehicle.x" in first:
        xkinds.append(("distance", "vehicle.x", "distance [m]"))
    per_group = 2 if difference is not None else 1
    figures = []
    for kind, xkey, xlabel in xkinds:
        ratios = [2, 1] * len(groups) if difference is not None else [1] * len(groups)
        height = (2.2 + (1.1 if difference is not None else 0.0)) * len(groups)
        fig, axs = plt.subplots(len(ratios), 1, figsize=(9, max(height, 2.5)), sharex=True, squeeze=False,
                                gridspec_kw={"height_ratios": ratios})
        for gi, (title, unit, cols) in enumerate(groups):
            ax = axs[gi * per_group, 0]
            for si, (label, data) in enumerate(datasets.items()):
                for ci, c in enumerate(cols):
                    if c in data and xkey in data:
                        name = c if len(datasets) == 1 else f"{c} ({label})"
                        ax.plot(data[xkey], data[c], label=name, lw=1.2 if si else 1.0, color=f"C{ci}",
                                linestyle=LINESTYLES[si % len(LINESTYLES)])
            ax.set_ylabel(f"{title} [{unit}]" if unit else title)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="best")
            if difference is not None:
                dax = axs[gi * per_group + 1, 0]
                dax.axhline(0.0, color="0.6", lw=0.6)
                for ci, c in enumerate(cols):
                    if c in difference and xkey in difference:
                        dax.plot(difference[xkey], difference[c], color=f"C{ci}", lw=1.0,
                                 label=f"{c}: {difference_label}")
                dax.set_ylabel(f"\u0394 [{unit}]" if unit else "\u0394", fontsize=8)
                dax.grid(True, alpha=0.3)
                dax.legend(fontsize=6, loc="best")
        axs[-1, 0].set_xlabel(xlabel)
        fig.tight_layout()
        figures.append((kind, fig))
    return figures


def plot_results(datasets: Mapping[str, Mapping[str, Any]], out_dir: Path, prefix: str = "", *,
                 difference: Mapping[str, Any] | None = None, difference_label: str = "difference",
                 fallback: Sequence[str] | None = None) -> list[Path]:
    """PNG files ``{prefix}time.png`` (and ``{prefix}distance.png``) of :func:`make_figures`."""
    import matplotlib.pyplot as plt
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for kind, fig in make_figures(datasets, difference=difference, difference_label=difference_label,
                                  fallback=fallback):
        p = out_dir / f"{prefix}{kind}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
