"""``geometries_cdf.png``: how close each backend lands to the global optimum over the
random whole-scenario geometries of ``python -m compare.gap --geometries K``."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def fig_geometries_cdf(out: Path, stats: dict) -> list[str]:
    """The empirical distribution over geometries (positive optimum only) of each
    backend's certified gap (bound - AESR) / bound, in %; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = {k[len("certified_gap_"):]: v["values_pct"] for k, v in stats.items()
              if k.startswith("certified_gap_") and v.get("values_pct")}
    if not series:
        return []
    fig, ax = plt.subplots(figsize=(3.5, 2.6), dpi=150)
    styles = {"nlp": ("tab:blue", "-"), "sca": ("tab:red", "--"), "global": ("black", ":")}
    floor = 1e-4   # a gap of 0 is drawn at this floor of the log axis
    for backend, values in sorted(series.items()):
        v = np.sort(np.maximum(np.asarray(values, dtype=float), floor))
        frac = np.arange(1, v.size + 1) / v.size
        colour, ls = styles.get(backend, ("gray", "-."))
        i95 = min(v.size - 1, int(np.ceil(0.95 * v.size)) - 1)
        ax.step(v, frac, where="post", color=colour, ls=ls, lw=1.4,
                label=f"{backend}: 95 % within {v[i95]:.2g} %")
    ax.set_xscale("log")
    ax.set_xlabel("certified gap (bound − AESR) / bound [%]", fontsize=8)
    ax.set_ylabel("fraction of geometries", fontsize=8)
    ax.set_ylim(0, 1.02)
    ax.axhline(0.95, color="0.6", lw=0.6)
    ax.tick_params(labelsize=8)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(f"{stats['positive']} geometries with optimum > 0 "
                 f"({stats['zero_optimum']} with optimum 0 not shown)", fontsize=8)
    fig.tight_layout()
    made = []
    for ext in ("png", "pdf"):
        fig.savefig(out / f"geometries_cdf.{ext}")
        made.append(f"geometries_cdf.{ext}")
    plt.close(fig)
    return made
