"""``geometries_cdf.{png,pdf}``: how close each backend lands to the global optimum over
the random whole scenarios of ``python -m compare.gap --geometries K``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import style

#: [%] the distances from the certified optimum whose shares the figure reads off
MARKS_PCT = (0.1, 1.0)


def fig_geometries_cdf(out: Path, stats: dict) -> list[str]:
    """The empirical distribution, over the scenarios whose optimum is positive (the
    zero-optimum ones apart, counted in the title), of each backend's certified gap
    (bound - AESR) / bound [%] (jtpo; line style per backend as in every figure), with
    each backend's share within 0.1 % and 1 % in its legend entry; returns the files
    written."""
    series = {k[len("certified_gap_"):]: v for k, v in stats.items()
              if k.startswith("certified_gap_") and v.get("values_pct")}
    if not series:
        return []
    fig, axs = style.figure(style.ONE_COLUMN, 3.1)
    ax = axs[0, 0]
    floor = 1e-3   # a gap of 0 is drawn at this floor of the log axis [%]
    for backend, st in sorted(series.items()):
        v = np.sort(np.maximum(np.asarray(st["values_pct"], dtype=float), floor))
        frac = np.arange(1, v.size + 1) / v.size
        kw = style.line("jtpo", backend)
        kw.pop("marker", None)
        kw.pop("markerfacecolor", None)
        kw["label"] = (f"{style.BACKEND_LABEL.get(backend, backend)}: {100 * st['within_0.1pct']:.1f} % within "
                       f"0.1 %, {100 * st['within_1pct']:.1f} % within 1 %")
        ax.step(v, frac, where="post", **kw)
    for x in MARKS_PCT:
        ax.axvline(x, color="0.6", lw=0.6, zorder=1)
    ax.set_xscale("log")
    ax.set_xlabel("certified gap (bound − AESR) / bound [%]")
    ax.set_ylabel("fraction of scenarios")
    ax.set_ylim(0, 1.02)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=1)
    ax.set_title(f"JTPO, {stats['positive']} random scenarios with optimum > 0\n"
                 f"({stats['zero_optimum']} with optimum 0 apart; 0 drawn at {floor:g} %)")
    fig.tight_layout()
    made: list[str] = []
    style.save(fig, out, "geometries_cdf", made)
    return made
