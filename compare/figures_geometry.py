"""``geometries_cdf.{png,pdf}``: how close each backend lands to the global optimum over
the random whole-scenario geometries of ``python -m compare.gap --geometries K``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import style


def fig_geometries_cdf(out: Path, stats: dict) -> list[str]:
    """The empirical distribution over geometries (positive optimum only) of each
    backend's certified gap (bound - AESR) / bound [%] (jtpo; line style per backend as
    in every figure); returns the files written."""
    series = {k[len("certified_gap_"):]: v["values_pct"] for k, v in stats.items()
              if k.startswith("certified_gap_") and v.get("values_pct")}
    if not series:
        return []
    fig, axs = style.figure(style.ONE_COLUMN, 2.9)
    ax = axs[0, 0]
    floor = 1e-3   # a gap of 0 is drawn at this floor of the log axis [%]
    for backend, values in sorted(series.items()):
        v = np.sort(np.maximum(np.asarray(values, dtype=float), floor))
        frac = np.arange(1, v.size + 1) / v.size
        i95 = min(v.size - 1, int(np.ceil(0.95 * v.size)) - 1)
        kw = style.line("jtpo", backend)
        kw.pop("marker", None)
        kw.pop("markerfacecolor", None)
        kw["label"] = f"{style.BACKEND_LABEL.get(backend, backend)}: 95 % of geometries within {v[i95]:.3g} %"
        ax.step(v, frac, where="post", **kw)
    ax.set_xscale("log")
    ax.set_xlabel("certified gap (bound − AESR) / bound [%]")
    ax.set_ylabel("fraction of geometries")
    ax.set_ylim(0, 1.02)
    ax.axhline(0.95, color="0.6", lw=0.6)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=1)
    ax.set_title(f"JTPO, {stats['positive']} random geometries, optimum > 0\n"
                 f"({stats['zero_optimum']} with optimum 0 left out; 0 drawn at {floor:g} %)")
    fig.tight_layout()
    made: list[str] = []
    style.save(fig, out, "geometries_cdf", made)
    return made
