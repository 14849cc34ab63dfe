"""Figures of the comparison, from the harness's case records (PNG and PDF, print size).

Every figure draws whatever T and L the study holds: the paper's cases (Figs. 2-3: T = 60 and
42 s at L = 400) are replaced by the nearest ones in the study, and the figure says so. A
figure that cannot be drawn (e.g. fig5 with a single L) is reported by :func:`make_all`,
never skipped in silence. Colours, line styles and sizes come from :mod:`compare.style`;
the measurements (speeds, hover slots, distances) from :mod:`compare.report`, so the
figures and the report against the paper show the same numbers.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from . import style
from .report import (L_of, T_of, design_row, fmt_L, hover_slots, max_distance, max_power_diff, nearest,
                     row, speeds)

log = logging.getLogger("compare.figures")

SCHEMES = ("jtpo", "poft", "ftp-inf")
PAPER_FIG23 = ((60.0, 400.0), (42.0, 400.0))                    # Figs. 2 and 3 of the paper
PAPER_MULTISTART = ((42.0, 400.0), (60.0, 400.0), (80.0, 1000.0))  # the NOTES' reference cases


class Skip(Exception):
    """A figure the study's data cannot support; the message says why."""


def _pick(cases, wanted):
    """The distinct cases nearest to each (T, L) of ``wanted`` (in that order), and a note
    naming the substitutes ('' when every wanted case is in the study)."""
    picked, subs = [], []
    for T, L in wanted:
        c = nearest(cases, T, L)
        if c is None:
            continue
        if (T_of(c), L_of(c)) != (T, L):
            subs.append(f"T = {T:g} s, L = {fmt_L(L)} -> T = {T_of(c):g} s, L = {fmt_L(L_of(c))}")
        if c not in picked:
            picked.append(c)
    note = ("not in this study, nearest shown: " + "; ".join(subs)) if subs else ""
    return picked, note


def _case_title(c, letter=None):
    head = f"({letter}) " if letter else ""
    return f"{head}T = {T_of(c):g} s, L = {fmt_L(L_of(c))}"


def _by_L(cases):
    Ls = sorted({L_of(c) for c in cases})
    return Ls, {L: sorted((c for c in cases if L_of(c) == L), key=T_of) for L in Ls}


def _legend_below(fig, axes, ncol=3, extra=()):
    """One legend for the figure, under the axes (entries collected from every axes)."""
    handles, labels = [], []
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels and not lab.startswith("_"):
                handles.append(h)
                labels.append(lab)
    for h, lab in extra:
        handles.append(h)
        labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=ncol)


def _note(fig, note):
    if note:
        fig.suptitle(note, fontsize=style.FONT_PT, style="italic")


# ----------------------------------------------------------------------------------
# fig2: trajectories
# ----------------------------------------------------------------------------------
def fig_trajectories(out, cases, made):
    picked, note = _pick(cases, PAPER_FIG23)
    picked = sorted(picked, key=T_of)
    if not picked:
        raise Skip("no case")
    n = len(picked)
    fig, axes = style.figure(style.TWO_COLUMN, 2.55, 1, n, layout="constrained")
    for k, (ax, c) in enumerate(zip(axes[0], picked)):
        s = c["scenario"]
        bob, eve = s["bob"], s["eve"]
        # Bob and Eve first and small, so nothing on the trajectory hides behind them
        ax.plot(*bob, marker="P", color="0.3", ms=4, ls="none", zorder=1, label="Bob")
        ax.plot(*eve, marker="X", color="0.3", ms=4, ls="none", zorder=1, label="Eve")
        ax.plot(*s["q_start"], marker=">", color="0.3", ms=3.5, ls="none", label=r"$q_I$ / $q_F$")
        ax.plot(*s["q_end"], marker="<", color="0.3", ms=3.5, ls="none")
        ins = ax.inset_axes([0.62, 0.56, 0.36, 0.42])
        ins.plot(*bob, marker="P", color="0.3", ms=5, ls="none", zorder=1)
        texts = []
        for scheme in SCHEMES:
            for backend in ("nlp", "sca"):
                r = row(c, scheme, backend)
                if r is None or r.get("trajectory") is None:
                    continue
                q = np.asarray(r["trajectory"])
                kw = style.line(scheme, backend)
                kw["markevery"] = max(1, len(q) // 8)
                ax.plot(q[:, 0], q[:, 1], **kw, zorder=2)
                ins.plot(q[:, 0], q[:, 1], **{**kw, "marker": None, "label": None}, zorder=2)
                h = hover_slots(c, r)
                if h.size:
                    # hover slots: a filled dot at each, on top of everything
                    ins.plot(q[h, 0], q[h, 1], ls="none", marker="o", ms=4 if backend == "nlp" else 2.5,
                             color=kw["color"], zorder=3)
                    ax.plot(q[h, 0], q[h, 1], ls="none", marker="o", ms=3, color=kw["color"], zorder=3)
                    if backend == "nlp" or row(c, scheme, "nlp") is None:
                        texts.append(f"{style.scheme_label(scheme)}: {h.size} at ({q[h, 0].mean():.0f}, "
                                     f"{q[h, 1].mean():.0f})")
        half = 30.0
        ins.set_xlim(bob[0] - half, bob[0] + half)
        ins.set_ylim(bob[1] - half, bob[1] + half)
        ins.set_aspect("equal")
        ins.tick_params(labelsize=style.FONT_PT, length=2, pad=1)
        ins.set_title(f"around Bob (±{half:g} m)", pad=2)
        ins.grid(False)
        ax.text(0.02, 0.02, ("hover slots (dots):\n" + "\n".join(texts)) if texts else "no hover slots",
                transform=ax.transAxes, va="bottom", ha="left")
        ax.set_title(_case_title(c, "abcd"[k]))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
    _legend_below(fig, axes, ncol=5, extra=[(axes[0][0].plot([], [], ls="none", marker="o", color="0.3", ms=3)[0],
                                              "hover slot")])
    _note(fig, note)
    style.save(fig, out, "fig2_trajectories", made)


# ----------------------------------------------------------------------------------
# fig3: power and speed
# ----------------------------------------------------------------------------------
def fig_power_speed(out, cases, made):
    picked, note = _pick(cases, PAPER_FIG23)
    if not picked:
        raise Skip("no case")
    n = len(picked)
    fig, axes = style.figure(style.TWO_COLUMN, 1.75 * n + 0.6, n, 2, layout="constrained")
    letters = iter("abcdefgh")
    for i, c in enumerate(picked):
        s = c["scenario"]
        p_max, p_bar = 10 ** (s["p_max_dbm"] / 10), None  # [mW]
        p_bar = p_max / 2 if s.get("p_avg_dbm") is None else 10 ** (s["p_avg_dbm"] / 10)
        axp, axv = axes[i]
        for scheme in SCHEMES:
            for backend in ("nlp", "sca"):
                r = row(c, scheme, backend)
                if r is None or r.get("power") is None:
                    continue
                P = np.asarray(r["power"]) * 1e3
                v = speeds(c, r)
                kw = style.line(scheme, backend)
                kw["markevery"] = max(1, len(P) // 10)
                axp.plot(np.arange(1, len(P) + 1), P, **kw)
                axv.plot(np.arange(1, len(v) + 1), v, **kw)
        axp.axhline(p_bar, color="0.3", lw=0.8, ls=(0, (4, 1, 1, 1)), label=r"$\bar P$ (average budget)")
        axp.set_ylim(-0.03 * p_max, 1.08 * p_max)
        axp.set_ylabel("power P[n] [mW]")
        axp.set_title(f"({next(letters)}) power, {_case_title(c)}")
        axv.axhline(s["v_max"], color="0.3", lw=0.8, ls=(0, (4, 1, 1, 1)), label=r"$V_{max}$")
        axv.set_ylim(0.0, 1.08 * s["v_max"])
        axv.set_ylabel("speed [m/s]")
        axv.set_title(f"({next(letters)}) speed, {_case_title(c)}")
        for ax in (axp, axv):
            ax.set_xlim(0.5, s["T"] / s["dt"] + 0.5)
        axp.set_xlabel("slot n")
        axv.set_xlabel("slot n (speed from slot n to n + 1)")
    _legend_below(fig, axes, ncol=4)
    _note(fig, note)
    style.save(fig, out, "fig3_power_speed", made)


# ----------------------------------------------------------------------------------
# fig4: AESR against T, and relative to the certified bound
# ----------------------------------------------------------------------------------
def _series(group, scheme, backend, key="aesr"):
    pts = [(T_of(c), r[key]) for c in group for r in [row(c, scheme, backend)] if r is not None
           and r.get(key) is not None]
    return tuple(zip(*pts)) if pts else ((), ())


def fig_aesr_vs_T(out, cases, made):
    Ls, groups = _by_L(cases)
    if not Ls:
        raise Skip("no case")
    n = len(Ls)
    fig, axes = style.figure(style.TWO_COLUMN if n > 1 else style.ONE_COLUMN, 3.9, 2, n, layout="constrained",
                             sharex="col")
    has_bound = False
    for j, L in enumerate(Ls):
        top, bot = axes[0][j], axes[1][j]
        g = groups[L]
        for scheme in SCHEMES:
            for backend in ("nlp", "sca"):
                t, a = _series(g, scheme, backend)
                if t:
                    top.plot(t, a, **style.line(scheme, backend))
                t, cg = _series(g, scheme, backend, "certified_gap")
                if t:
                    bot.plot(t, np.maximum(cg, 1e-4), **style.line(scheme, backend))
        bt = [(T_of(c), c["bound"]["value"]) for c in g if (c.get("bound") or {}).get("value") is not None]
        if bt:
            has_bound = True
            top.plot(*zip(*bt), **style.bound_line())
        top.set_title(f"({'abcdef'[j]}) L = {fmt_L(L)}")
        bot.set_yscale("log")
        bot.set_xlabel("flight period T [s]")
        if len(g) == 1:
            top.set_xlim(T_of(g[0]) - 2.5, T_of(g[0]) + 2.5)
    axes[0][0].set_ylabel("AESR [bits/channel use]")
    axes[1][0].set_ylabel("below the bound [%]\n(bound - AESR) / bound")
    if not has_bound:
        for ax in axes[1]:
            ax.text(0.5, 0.5, "no certified bound in this study (--no-bound)", transform=ax.transAxes,
                    ha="center", va="center")
    else:  # one log scale for the whole row, so panels compare
        lo = min(ax.get_ylim()[0] for ax in axes[1])
        hi = max(ax.get_ylim()[1] for ax in axes[1])
        for ax in axes[1]:
            ax.set_ylim(lo, hi)
    _legend_below(fig, axes, ncol=4 if n > 1 else 2)
    style.save(fig, out, "fig4_aesr_vs_T", made)


# ----------------------------------------------------------------------------------
# fig5: what the blocklength changes in the JTPO design
# ----------------------------------------------------------------------------------
def fig_blocklength_effect(out, cases, made):
    Ls = sorted({L_of(c) for c in cases})
    if len(Ls) < 2:
        raise Skip(f"needs two or more L values, the study has {len(Ls)}")
    # the T of the paper's Figs. 2-3 (nearest available), among the T that have every L... or most
    Ts = sorted({T_of(c) for c in cases})
    want = []
    for T in (60.0, 42.0):
        Tn = min(Ts, key=lambda x: (abs(x - T), x))
        if Tn not in want:
            want.append(Tn)
    want.sort()
    n = len(want)
    fig, axes = style.figure(style.TWO_COLUMN if n > 1 else style.ONE_COLUMN, 4.3, 2, n, layout="constrained")
    backends_used = set()
    for j, T in enumerate(want):
        des = {}
        for c in cases:
            if T_of(c) == T:
                r = design_row(c, "jtpo")
                if r is not None and r.get("power") is not None:
                    des[L_of(c)] = (c, r)
        top, bot = axes[0][j], axes[1][j]
        keys = sorted(des)
        for i, L in enumerate(keys):
            c, r = des[L]
            backends_used.add(r["backend"])
            q = np.asarray(r["trajectory"])
            P = np.asarray(r["power"]) * 1e3
            color = style.shade("jtpo", i, len(keys))
            kw = {**style.BACKEND_LINE[r["backend"]], "color": color, "label": f"L = {fmt_L(L)}",
                  "markevery": max(1, len(P) // 8)}
            kw["marker"] = "os^Dv"[i % 5]
            top.plot(q[:, 0], q[:, 1], **kw)
            bot.plot(np.arange(1, len(P) + 1), P, **kw)
        s = des[keys[0]][0]["scenario"] if keys else None
        if s:
            top.plot(*s["bob"], marker="P", color="0.3", ms=4, ls="none", zorder=1)
            top.annotate("Bob", s["bob"], xytext=(3, -9), textcoords="offset points")
        pairs = [(a, b) for a in keys for b in keys if a < b]
        if pairs:
            dq = max(((max_distance(des[a][1], des[b][1]), a, b) for a, b in pairs), key=lambda x: x[0][0])
            dp = max(((max_power_diff(des[a][1], des[b][1]), a, b) for a, b in pairs), key=lambda x: x[0][0])
            (dqv, dqn), qa, qb = dq
            (dpv, dpn), pa, pb = dp
            top.text(0.97, 0.5, f"largest distance\n{dqv:.1f} m (slot {dqn + 1},\nL = {fmt_L(qa)} vs {fmt_L(qb)})",
                     transform=top.transAxes, ha="right", va="center")
            qa_, qb_ = np.asarray(des[qa][1]["trajectory"])[dqn], np.asarray(des[qb][1]["trajectory"])[dqn]
            top.plot(*qa_, marker="o", ms=6, mfc="none", color="k", ls="none")
            pa_, pb_ = (np.asarray(des[x][1]["power"])[dpn] * 1e3 for x in (pa, pb))
            bot.annotate("", xy=(dpn + 1, pa_), xytext=(dpn + 1, pb_),
                         arrowprops={"arrowstyle": "<->", "color": "k", "lw": 0.8, "shrinkA": 0, "shrinkB": 0})
            bot.text(0.03, 0.5, f"largest difference\n{dpv:.0f} mW (slot {dpn + 1},\nL = {fmt_L(pa)} vs {fmt_L(pb)})",
                     transform=bot.transAxes, ha="left", va="center")
        top.set_title(f"({'ab'[j]}) JTPO trajectory, T = {T:g} s")
        top.set_xlabel("x [m]")
        top.set_ylabel("y [m]")
        top.set_aspect("equal", adjustable="datalim")
        bot.set_title(f"({'cd'[j]}) JTPO power, T = {T:g} s")
        bot.set_xlabel("slot n")
        bot.set_ylabel("power P[n] [mW]")
        if s:
            bot.set_xlim(0.5, s["T"] / s["dt"] + 0.5)
    _legend_below(fig, axes[0][:1], ncol=len(Ls))
    fig.suptitle("JTPO designs of the " + "/".join(b.upper() for b in sorted(backends_used))
                 + " backend, one shade per blocklength", fontsize=style.FONT_PT)
    style.save(fig, out, "fig5_blocklength_effect", made)


# ----------------------------------------------------------------------------------
# gap_vs_T and certified_gap_vs_T: one panel per L
# ----------------------------------------------------------------------------------
def _panels_vs_T(out, cases, made, *, key, series, ylabel, stem, log_y=False, title=None):
    Ls, groups = _by_L(cases)
    if not Ls:
        raise Skip("no case")
    n = len(Ls)
    fig, axes = style.figure(style.TWO_COLUMN if n > 1 else style.ONE_COLUMN, 2.5, 1, n,
                             layout="constrained", sharey=True)
    plotted = False
    for j, L in enumerate(Ls):
        ax = axes[0][j]
        for scheme, backend, kw in series:
            t, g = _series(groups[L], scheme, backend, key)
            if t:
                g = np.maximum(g, 1e-4) if log_y else np.asarray(g)
                ax.plot(t, g, **kw)
                plotted = True
        if not log_y:
            ax.axhline(0.0, color="k", lw=0.6)
        ax.set_title(f"({'abcdef'[j]}) L = {fmt_L(L)}")
        ax.set_xlabel("flight period T [s]")
        if len(groups[L]) == 1:
            ax.set_xlim(T_of(groups[L][0]) - 2.5, T_of(groups[L][0]) + 2.5)
        if log_y:
            ax.set_yscale("log")
    if not plotted:
        import matplotlib.pyplot as plt

        plt.close(fig)
        raise Skip(f"no {key} values (needs both backends" + (" and the bound)" if "certified" in key else ")"))
    axes[0][0].set_ylabel(ylabel)
    if title:
        fig.suptitle(title, fontsize=style.FONT_PT)
    _legend_below(fig, axes, ncol=3)
    style.save(fig, out, stem, made)


def fig_gap_vs_T(out, cases, made):
    """(AESR_nlp - AESR_sca) / AESR_nlp of every scheme against T, one panel per L."""
    series = [(s, "nlp", {"color": style.SCHEME_COLOR[s], "linestyle": "-", "marker": "o",
                          "markerfacecolor": "none", "label": style.scheme_label(s)}) for s in SCHEMES]
    _panels_vs_T(out, cases, made, key="gap_pct", series=series,
                 ylabel="SCA below NLP [%]\n(AESR_nlp - AESR_sca) / AESR_nlp", stem="gap_vs_T")


def fig_certified_gap_vs_T(out, cases, made):
    """(bound - AESR) / bound of every backend's JTPO design against T, one panel per L."""
    series = [("jtpo", b, style.line("jtpo", b)) for b in ("nlp", "sca")]
    _panels_vs_T(out, cases, made, key="certified_gap", series=series,
                 ylabel="below the bound [%]\n(bound - AESR) / bound", stem="certified_gap_vs_T", log_y=True,
                 title="JTPO: distance from the global optimum, at most")


# ----------------------------------------------------------------------------------
# multistart: the local optima the NLP starts reach
# ----------------------------------------------------------------------------------
def fig_multistart(out, cases, made):
    with_starts = [c for c in cases if (r := row(c, "jtpo", "nlp")) is not None
                   and any(v is not None for v in r["starts"])]
    if not with_starts:
        raise Skip("no NLP JTPO row with start records")
    picked, note = _pick(with_starts, PAPER_MULTISTART)
    picked = sorted(picked, key=lambda c: (L_of(c), T_of(c)))
    n = len(picked)
    fig, axes = style.figure(style.TWO_COLUMN if n > 1 else style.ONE_COLUMN, 2.6, 1, n, layout="constrained")
    for j, (ax, c) in enumerate(zip(axes[0], picked)):
        r = row(c, "jtpo", "nlp")
        vals = np.array([v for v in r["starts"] if v is not None])
        zero = int(np.sum(vals <= 0.0))
        pos = vals[vals > 0.0]
        best = r["aesr"]
        counts = np.array([1])
        # distinct local optima: equal to 1e-6 relative (the starts converge to ~1e-12)
        if pos.size:
            keys = np.round(pos / max(best, 1e-300), 6)
            uniq, counts = np.unique(keys, return_counts=True)
            xs = uniq * best
            ax.vlines(xs, 0, counts, color=style.SCHEME_COLOR["jtpo"], lw=1.5)
            ax.plot(xs, counts, "o", color=style.SCHEME_COLOR["jtpo"], ms=3, label="local optimum (starts)")
            lo, hi = min(xs.min(), best), max(xs.max(), best)
        else:
            lo = hi = best
        sca = row(c, "jtpo", "sca")
        ax.axvline(best, color="k", lw=1.0, label="returned (after local search)")
        if sca is not None:
            ax.axvline(sca["aesr"], color=style.SCHEME_COLOR["jtpo"], ls="--", lw=1.0, label="SCA")
            lo, hi = min(lo, sca["aesr"]), max(hi, sca["aesr"])
        bound = (c.get("bound") or {}).get("value")
        if bound is not None:
            ax.axvline(bound, **{**style.BOUND_LINE, "label": style.BOUND_LABEL})
            hi = max(hi, bound)
        pad = 0.06 * (hi - lo) if hi > lo else 0.01 * hi
        ax.set_xlim(lo - pad, hi + pad)
        ax.set_ylim(0, counts.max() * 1.15)
        ax.set_title(f"({'abcdef'[j]}) T = {T_of(c):g} s, L = {fmt_L(L_of(c))}\n{len(vals)} starts, "
                     f"{zero} at AESR 0 (not shown)")
        ax.set_xlabel("AESR [bits/channel use]")
        ax.xaxis.get_major_formatter().set_useOffset(False)
        ax.locator_params(axis="x", nbins=4)
        if j == 0:
            ax.set_ylabel("starts")
    _legend_below(fig, axes, ncol=4)
    _note(fig, note)
    style.save(fig, out, "multistart", made)


FIGURES = (fig_trajectories, fig_power_speed, fig_aesr_vs_T, fig_blocklength_effect, fig_gap_vs_T,
           fig_certified_gap_vs_T, fig_multistart)


def make_all(out: Path, cases: list[dict], geo_cases: list[dict] = ()) -> tuple[list[str], list[str]]:
    """Write every figure the cases allow into ``out``.

    Returns ``(made, skipped)``: the file names written, and for each figure that could not
    be drawn, ``"name: why"``.
    """
    out = Path(out)
    made: list[str] = []
    skipped: list[str] = []
    cases = [c for c in cases if c.get("rows")]
    for fn in FIGURES:
        try:
            fn(out, cases, made)
        except Skip as exc:
            skipped.append(f"{fn.__name__.removeprefix('fig_')}: {exc}")
            log.warning("figure %s skipped: %s", fn.__name__, exc)
    return made, skipped
