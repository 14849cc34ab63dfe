"""Figures of the comparison (matplotlib, PNG), from the harness's case records."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STYLE = {"jtpo": "-", "poft": "--", "ftp-inf": ":"}
MARK = {"nlp": "o", "sca": "s"}
COLOR = {("jtpo", "nlp"): "C0", ("jtpo", "sca"): "C1", ("poft", "nlp"): "C2", ("poft", "sca"): "C3",
         ("ftp-inf", "nlp"): "C4", ("ftp-inf", "sca"): "C5"}


def _find(cases, T, L=400.0):
    for c in cases:
        if c["scenario"]["T"] == T and float(c["scenario"]["L"]) == L:
            return c
    return None


def _save(fig, out: Path, name: str, made: list) -> None:
    fig.tight_layout()
    tmp = out / f".{name}.tmp.png"
    fig.savefig(tmp, dpi=120)
    tmp.replace(out / name)
    plt.close(fig)
    made.append(name)


def fig_trajectories(out, cases, made):
    picked = [(T, _find(cases, T)) for T in (42.0, 60.0)]
    picked = [(T, c) for T, c in picked if c is not None]
    if not picked:
        return
    fig, axes = plt.subplots(1, len(picked), figsize=(6 * len(picked), 5), squeeze=False)
    for ax, (T, case) in zip(axes[0], picked):
        s = case["scenario"]
        for r in case["rows"]:
            if r["trajectory"] is None:
                continue
            q = np.asarray(r["trajectory"])
            ax.plot(q[:, 0], q[:, 1], STYLE[r["scheme"]], color=COLOR[r["scheme"], r["backend"]],
                    marker=MARK[r["backend"]], markevery=6, ms=4, label=f"{r['scheme']} ({r['backend']})")
        ax.plot(*s["bob"], "k^", ms=10, label="Bob")
        ax.plot(*s["eve"], "rv", ms=10, label="Eve")
        ax.plot(*s["q_start"], "g>", ms=8, label="start")
        ax.plot(*s["q_end"], "g<", ms=8, label="end")
        ax.set_title(f"T = {T:g} s, L = 400")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="best")
    _save(fig, out, "fig2_trajectories.png", made)


def fig_power_speed(out, cases, made):
    picked = [(T, _find(cases, T)) for T in (60.0, 42.0)]
    picked = [(T, c) for T, c in picked if c is not None]
    if not picked:
        return
    fig, axes = plt.subplots(len(picked), 2, figsize=(12, 4 * len(picked)), squeeze=False)
    for row, (T, case) in enumerate(picked):
        s = case["scenario"]
        for r in case["rows"]:
            if r["power"] is None:
                continue
            P = np.asarray(r["power"]) * 1e3
            q = np.asarray(r["trajectory"])
            v = np.linalg.norm(np.diff(q, axis=0), axis=1) / s["dt"]
            kw = dict(color=COLOR[r["scheme"], r["backend"]], linestyle=STYLE[r["scheme"]],
                      marker=MARK[r["backend"]], markevery=6, ms=3, label=f"{r['scheme']} ({r['backend']})")
            axes[row][0].plot(np.arange(1, len(P) + 1), P, **kw)
            axes[row][1].plot(np.arange(1, len(v) + 1), v, **kw)
        axes[row][0].set_title(f"transmit power, T = {T:g} s")
        axes[row][0].set_xlabel("slot n")
        axes[row][0].set_ylabel("P[n] [mW]")
        axes[row][1].set_title(f"speed, T = {T:g} s")
        axes[row][1].set_xlabel("move n -> n+1")
        axes[row][1].set_ylabel("speed [m/s]")
        for ax in axes[row]:
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    _save(fig, out, "fig3_power_speed.png", made)


def _by_L(cases):
    Ls = sorted({float(c["scenario"]["L"]) for c in cases})
    return Ls, {L: sorted((c for c in cases if float(c["scenario"]["L"]) == L), key=lambda c: c["scenario"]["T"])
                for L in Ls}


def fig_aesr_vs_T(out, cases, made):
    Ls, groups = _by_L(cases)
    if not Ls:
        return
    fig, axes = plt.subplots(1, len(Ls), figsize=(5 * len(Ls), 4.2), squeeze=False, sharey=True)
    for ax, L in zip(axes[0], Ls):
        series: dict = {}
        for c in groups[L]:
            for r in c["rows"]:
                if r["aesr"] is not None:
                    series.setdefault((r["scheme"], r["backend"]), []).append((c["scenario"]["T"], r["aesr"]))
        for (scheme, backend), pts in sorted(series.items()):
            t, a = zip(*pts)
            ax.plot(t, a, STYLE[scheme], marker=MARK[backend], color=COLOR[scheme, backend],
                    label=f"{scheme} ({backend})")
        ax.set_title(f"L = {'inf' if math.isinf(L) else f'{L:g}'}")
        ax.set_xlabel("flight period T [s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("AESR [bits/channel use]")
    axes[0][-1].legend(fontsize=7)
    _save(fig, out, "fig4_aesr_vs_T.png", made)


def _pct_vs_T(out, cases, made, key, series, ylabel, name, title=None):
    """``row[key]`` [%] against T: for each L (its index i) and each (scheme, backend,
    plot style, label) in ``series(i)``, one line; nothing written when nothing to plot."""
    Ls, groups = _by_L(cases)
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    plotted = False
    for i, L in enumerate(Ls):
        for scheme, backend, style, label in series(i):
            pts = [(c["scenario"]["T"], r[key]) for c in groups[L] for r in c["rows"]
                   if r["scheme"] == scheme and r["backend"] == backend and r.get(key) is not None]
            if pts:
                t, g = zip(*pts)
                ax.plot(t, g, label=f"{label}, L = {'inf' if math.isinf(L) else f'{L:g}'}", **style)
                plotted = True
    if not plotted:
        plt.close(fig)
        return
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("flight period T [s]")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _save(fig, out, name, made)


def fig_gap_vs_T(out, cases, made):
    """(AESR_nlp - AESR_sca) / AESR_nlp of every scheme against T, one line per L."""
    _pct_vs_T(out, cases, made, "gap_pct",
              lambda i: [(s, "nlp", {"linestyle": STYLE[s], "marker": "o"}, s) for s in ("jtpo", "poft", "ftp-inf")],
              "gap (AESR_nlp - AESR_sca) / AESR_nlp [%]", "gap_vs_T.png")


def fig_certified_gap_vs_T(out, cases, made):
    """(bound - AESR) / bound of every backend's jtpo design against T, one line per L."""
    _pct_vs_T(out, cases, made, "certified_gap",
              lambda i: [("jtpo", b, {"linestyle": "-" if b == "nlp" else "--", "marker": MARK[b], "color": f"C{i}"},
                          f"jtpo {b}") for b in ("nlp", "sca")],
              "certified gap (bound - AESR) / bound [%]", "certified_gap_vs_T.png",
              title="distance from the global optimum, at most")


def fig_multistart(out, cases, made):
    picked = [c for c in (_find(cases, 42.0), _find(cases, 60.0), _find(cases, 80.0, 1000.0)) if c is not None]
    picked = [(c, r) for c in picked for r in c["rows"] if r["backend"] == "nlp" and r["scheme"] == "jtpo"
              and any(v is not None for v in r["starts"])]
    if not picked:
        return
    fig, axes = plt.subplots(1, len(picked), figsize=(5 * len(picked), 3.8), squeeze=False)
    for ax, (c, r) in zip(axes[0], picked):
        vals = np.array([v for v in r["starts"] if v is not None])
        ax.hist(vals, bins=30, color="C0")
        ax.axvline(r["aesr"], color="C3", lw=1.5, label=f"returned (after local search) {r['aesr']:.5f}")
        sca = next((x for x in c["rows"] if x["backend"] == "sca" and x["scheme"] == "jtpo"), None)
        if sca and sca["aesr"] is not None:
            ax.axvline(sca["aesr"], color="C1", ls="--", lw=1.5, label=f"SCA {sca['aesr']:.5f}")
        s = c["scenario"]
        ax.set_title(f"T = {s['T']:g} s, L = {s['L']}: {len(vals)} starts")
        ax.set_xlabel("AESR reached by the start [bits/channel use]")
        ax.set_ylabel("starts")
        ax.legend(fontsize=7)
    _save(fig, out, "multistart.png", made)


def make_all(out: Path, cases: list[dict], geo_cases: list[dict]) -> list[str]:
    """Write every figure the cases allow; returns the file names."""
    out = Path(out)
    made: list[str] = []
    for fn in (fig_trajectories, fig_power_speed, fig_aesr_vs_T, fig_gap_vs_T, fig_certified_gap_vs_T,
               fig_multistart):
        fn(out, cases, made)
    return made
