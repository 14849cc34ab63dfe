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
from .records import L_of, T_of, case_bound, fmt_L
from .report import backends_in, design_row, hover_slots, max_distance, max_power_diff, nearest, row, speeds

log = logging.getLogger("compare.figures")

SCHEMES = ("jtpo", "poft", "ftp-inf")
PAPER_FIG23 = ((60.0, 400.0), (42.0, 400.0))                    # Figs. 2 and 3 of the paper
ZERO_REL = 1e-6   # multistart: a start below 1e-6 x the best is at AESR 0
ZOOM_REL = 0.9    # multistart: the axis shows the optima within 10 % of the best
PAPER_MULTISTART = ((42.0, 400.0), (60.0, 400.0), (80.0, 1000.0))  # the NOTES' reference cases
#: What "the certified bound" of a case is, said on the figures that measure against it.
BOUND_NOTE = ("Bound: the lower of nlpsec.upper_bound and the global backend's certified bound on the joint "
              "problem (7); POFT and FTP-Inf are measured against it too.")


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
            # no-break spaces: a wrapped note never splits a (T, L) pair
            subs.append(f"({T:g}\u00a0s,\u00a0{fmt_L(L)})\u00a0\u2192 ({T_of(c):g}\u00a0s,\u00a0{fmt_L(L_of(c))})")
        if c not in picked:
            picked.append(c)
    note = ("the paper's (T, L) not in this study, nearest shown: " + "; ".join(subs)) if subs else ""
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
    # schemes in the order JTPO, POFT, FTP-Inf (NLP before SCA), then everything else
    order = [style.scheme_label(s) for s in SCHEMES]

    def rank(i):
        lab = labels[i]
        for k, name in enumerate(order):
            if lab.startswith(name + " ") or lab == name:
                return (k, "(SCA)" in lab, i)
        return (len(order), False, i)

    idx = sorted(range(len(labels)), key=rank)
    handles, labels = [handles[i] for i in idx], [labels[i] for i in idx]
    if fig.get_figwidth() < 0.5 * (style.ONE_COLUMN + style.TWO_COLUMN):
        ncol = min(ncol, 2)  # one column: two entries a row fit at 8 pt
    fig.legend(handles, labels, loc="outside lower center", ncol=ncol)


def _note(fig, note):
    if note:
        fig.suptitle(style.wrap(note, fig.get_figwidth()), fontsize=style.FONT_PT, style="italic")


# ----------------------------------------------------------------------------------
# fig2: trajectories
# ----------------------------------------------------------------------------------
def _people(ax, s, ms=5):
    """Bob and Eve as hollow markers on top: they never hide a trajectory or a hover dot."""
    ax.plot(*s["bob"], marker="^", mfc="none", mec="k", mew=0.9, ms=ms, ls="none", zorder=6, label="Bob")
    ax.plot(*s["eve"], marker="v", mfc="none", mec="k", mew=0.9, ms=ms, ls="none", zorder=6, label="Eve")


def fig_trajectories(out, cases, made):
    picked, note = _pick(cases, PAPER_FIG23)
    picked = sorted(picked, key=T_of)
    if not picked:
        raise Skip("no case")
    n = len(picked)
    # one column: the legend takes two entries a row, so the figure is taller
    fig, axes = style.figure(style.TWO_COLUMN if n > 1 else style.ONE_COLUMN, 2.75 if n > 1 else 3.5, 1, n,
                             layout="constrained")
    for k, (ax, c) in enumerate(zip(axes[0], picked)):
        s = c["scenario"]
        bob = s["bob"]
        _people(ax, s)
        ax.plot(*zip(s["q_start"], s["q_end"]), marker="D", color="0.35", ms=3, ls="none", zorder=6,
                label=r"$q_I$, $q_F$")
        half = 30.0  # [m] the inset's half width around Bob
        xs = [p[0] for p in (s["bob"], s["eve"], s["q_start"], s["q_end"])]
        ys = [p[1] for p in (s["bob"], s["eve"], s["q_start"], s["q_end"])]
        lines = []
        for scheme in ("ftp-inf", "poft", "jtpo"):
            for backend in backends_in([c]):
                r = row(c, scheme, backend)
                if r is None or r.get("trajectory") is None:
                    continue
                q = np.asarray(r["trajectory"])
                xs += [q[:, 0].min(), q[:, 0].max()]
                ys += [q[:, 1].min(), q[:, 1].max()]
                kw = style.line(scheme, backend, len(q), n_marks=6)
                if scheme == "ftp-inf":  # a wide pale band under JTPO, which it follows within metres
                    kw.update(linewidth=3.0, alpha=0.45)
                lines.append((scheme, backend, q, kw, hover_slots(c, r)))
        pad = 15.0
        x0, x1, y0, y1 = min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad
        # the inset sits in the empty band between the route and Eve, square, half the height
        side = 0.44 * (y1 - y0)
        ins = ax.inset_axes([x1 - pad - side - 0.12 * (x1 - x0), y0 + 0.15 * (y1 - y0), side, side],
                            transform=ax.transData)
        texts = []
        for scheme, backend, q, kw, h in lines:
            ax.plot(q[:, 0], q[:, 1], **kw)
            ins.plot(q[:, 0], q[:, 1], **{**kw, "marker": None, "label": None})
            if h.size:  # hover slots: a filled dot, over the line and under the hollow Bob
                dot = {"ls": "none", "marker": "o", "color": kw["color"], "zorder": 5,
                       "ms": 4.5 if backend == "nlp" else 2.5}
                ins.plot(q[h, 0], q[h, 1], **dot)
                ax.plot(q[h, 0], q[h, 1], **{**dot, "ms": 3})
                if backend == "nlp" or row(c, scheme, "nlp") is None:
                    x, y = q[h].mean(axis=0)
                    texts.append(f"{style.scheme_label(scheme)} {h.size} at ({x:.0f}, {y:.0f})")
        _people(ins, s, ms=7)
        # centred between Bob and JTPO's closest approach, wide enough to hold both
        near = next((q for sch, _, q, _, _ in reversed(lines) if sch == "jtpo"), None)
        centre = np.asarray(bob, dtype=float)
        if near is not None:
            d = np.linalg.norm(near - centre, axis=1)
            centre = 0.5 * (centre + near[d.argmin()])
            half = max(half, 0.5 * d.min() + 12.0)
        half = 10.0 * math.ceil(half / 10.0)
        ins.set_xlim(centre[0] - half, centre[0] + half)
        ins.set_ylim(centre[1] - half, centre[1] + half)
        ticks = np.arange(-half + 10, half, 10)
        ins.set_xticks(centre[0] + ticks, labels=[])
        ins.set_yticks(centre[1] + ticks, labels=[])
        ins.tick_params(length=2)
        ins.grid(False)
        ins.set_xlabel(f"near Bob, {2 * half:g} m wide", labelpad=1)
        ax.indicate_inset_zoom(ins, edgecolor="0.5", alpha=0.8)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
        ax.text(0.99, 0.98, "hover slots:\n" + ("\n".join(reversed(texts)) or "none"), transform=ax.transAxes,
                ha="right", va="top", linespacing=1.1)
        ax.set_title(_case_title(c, "abcd"[k]))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    dot = axes[0][0].plot([], [], ls="none", marker="o", color="0.35", ms=3)[0]
    _legend_below(fig, axes, ncol=5, extra=[(dot, "hover slot")])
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
        p_max = 10 ** (s["p_max_dbm"] / 10)  # [mW]
        p_bar = p_max / 2 if s.get("p_avg_dbm") is None else 10 ** (s["p_avg_dbm"] / 10)  # [mW], Scenario.p_avg
        axp, axv = axes[i]
        for scheme in SCHEMES:
            for backend in backends_in([c]):
                r = row(c, scheme, backend)
                if r is None or r.get("power") is None:
                    continue
                P = np.asarray(r["power"]) * 1e3
                v = speeds(c, r)
                kw = style.line(scheme, backend, len(P), n_marks=5)
                axp.plot(np.arange(1, len(P) + 1), P, **kw)
                axv.plot(np.arange(1, len(v) + 1), v, **kw)
        axp.axhline(p_bar, color="0.45", lw=0.8, ls=(0, (4, 1, 1, 1)), zorder=1, label=r"$\bar P$ (average budget)")
        axp.set_ylim(-0.03 * p_max, 1.08 * p_max)
        axp.set_ylabel("power P[n] [mW]")
        axp.set_title(f"({next(letters)}) power, {_case_title(c)}")
        axv.axhline(s["v_max"], color="0.45", lw=0.8, ls=(0, (4, 1, 1, 1)), zorder=1, label=r"$V_{max}$")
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
    noted = any(case_bound(c) is not None for c in cases)   # the note on the bound takes 1-3 lines on top
    fig, axes = style.figure(style.TWO_COLUMN if n > 1 else style.ONE_COLUMN,
                             3.9 + (0.2 if n > 1 else 0.45) * noted, 2, n, layout="constrained", sharex="col")
    has_bound = False
    for j, L in enumerate(Ls):
        top, bot = axes[0][j], axes[1][j]
        g = groups[L]
        for scheme in SCHEMES:
            for backend in backends_in(g):
                t, a = _series(g, scheme, backend)
                if t:
                    top.plot(t, a, **style.line(scheme, backend))
                t, cg = _series(g, scheme, backend, "certified_gap")
                if t:
                    bot.plot(t, np.maximum(cg, 1e-4), **style.line(scheme, backend))
        bt = [(T_of(c), case_bound(c)) for c in g if case_bound(c) is not None]
        if bt:
            has_bound = True
            top.plot(*zip(*bt), **style.bound_line())
        top.set_title(f"({'abcdef'[j]}) L = {fmt_L(L)}")
        style.percent_log_axis(bot)
        bot.set_xlabel("flight period T [s]")
        if len(g) == 1:
            top.set_xlim(T_of(g[0]) - 2.5, T_of(g[0]) + 2.5)
    axes[0][0].set_ylabel("AESR\n[bits/channel use]")
    axes[1][0].set_ylabel("below the bound [%]\n(bound - AESR) / bound")
    if not has_bound:
        for ax in axes[1]:
            ax.text(0.5, 0.5, "no certified bound in this study\n(--no-bound, no global backend)",
                    transform=ax.transAxes, ha="center", va="center")
    else:
        _note(fig, BOUND_NOTE)
    if has_bound:  # one log scale for the whole row, so panels compare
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
            kw = {**style.BACKEND_LINE[r["backend"]], "color": style.shade("jtpo", i, len(keys)),
                  "label": f"L = {fmt_L(L)}", "marker": "os^Dv"[i % 5],
                  # the lighter (shorter-L) curves wider, so a curve drawn over them leaves them visible
                  "linewidth": 1.0 + 1.6 * (len(keys) - 1 - i) / max(1, len(keys) - 1),
                  "markevery": (i * max(1, len(P) // 8) // max(1, len(keys)), max(1, len(P) // 8))}
            top.plot(q[:, 0], q[:, 1], **kw)
            bot.plot(np.arange(1, len(P) + 1), P, **kw)
        s = des[keys[0]][0]["scenario"] if keys else None
        if s:
            _people(top, s)
            top.annotate("Bob", s["bob"], xytext=(-5, -12), textcoords="offset points", ha="right")
            pts = [np.asarray(des[L][1]["trajectory"]) for L in keys]
            pts += [np.asarray([s[k]]) for k in ("bob", "eve", "q_start", "q_end")]
            allp = np.vstack(pts)
            top.set_xlim(allp[:, 0].min() - 25, allp[:, 0].max() + 15)
            top.set_ylim(allp[:, 1].min() - 15, allp[:, 1].max() + 15)
        dq_text = dp_text = ""
        pairs = [(a, b) for a in keys for b in keys if a < b]
        if pairs:
            (dqv, dqn), qa, qb = max(((max_distance(des[a][1], des[b][1]), a, b) for a, b in pairs),
                                     key=lambda x: x[0][0])
            (dpv, dpn), pa, pb = max(((max_power_diff(des[a][1], des[b][1]), a, b) for a, b in pairs),
                                     key=lambda x: x[0][0])
            vs = lambda a, b: "" if len(keys) == 2 else f", L = {fmt_L(a)} vs {fmt_L(b)}"  # noqa: E731
            dq_text = f"\nlargest distance {dqv:.1f} m (slot {dqn + 1}{vs(qa, qb)}, circled)"
            dp_text = f"\nlargest difference {dpv:.0f} mW (slot {dpn + 1}{vs(pa, pb)}, arrow)"
            top.plot(*np.asarray(des[qa][1]["trajectory"])[dqn], marker="o", ms=7, mfc="none", mec="k",
                     mew=0.8, ls="none", zorder=7)
            pa_, pb_ = (np.asarray(des[x][1]["power"])[dpn] * 1e3 for x in (pa, pb))
            bot.annotate("", xy=(dpn + 1, pa_), xytext=(dpn + 1, pb_), zorder=7,
                         arrowprops={"arrowstyle": "<->", "color": "k", "lw": 0.9, "shrinkA": 0, "shrinkB": 0})
        top.set_title(f"({'ab'[j]}) JTPO trajectory, T = {T:g} s" + dq_text)
        top.set_xlabel("x [m]")
        top.set_ylabel("y [m]")
        top.set_aspect("equal", adjustable="box")
        bot.set_title(f"({'cd'[j]}) JTPO power, T = {T:g} s" + dp_text)
        bot.set_xlabel("slot n")
        bot.set_ylabel("power P[n] [mW]")
        if s:
            bot.set_xlim(0.5, s["T"] / s["dt"] + 0.5)
            p_max = 10 ** (s["p_max_dbm"] / 10)
            bot.set_ylim(-0.03 * p_max, 1.08 * p_max)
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
            style.percent_log_axis(ax)
    if not plotted:
        import matplotlib.pyplot as plt

        plt.close(fig)
        raise Skip(f"no {key} values (" + ("needs the certified bound: run without --no-bound)" if "certified" in key
                                          else "needs both backends, nlp and sca)"))
    axes[0][0].set_ylabel(ylabel)
    if title:
        fig.suptitle(style.wrap(title, fig.get_figwidth()), fontsize=style.FONT_PT)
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
    series = [("jtpo", b, style.line("jtpo", b)) for b in ("nlp", "sca", "global")]
    _panels_vs_T(out, cases, made, key="certified_gap", series=series,
                 ylabel="below the bound [%]\n(bound - AESR) / bound", stem="certified_gap_vs_T",
                 log_y=True, title="JTPO: distance from the global optimum, at most. Bound: the lower of "
                                   "nlpsec.upper_bound and the global backend's.")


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
        best = r["aesr"]
        zero = int(np.sum(vals <= ZERO_REL * best))          # AESR 0 (to rounding)
        low = int(np.sum((vals > ZERO_REL * best) & (vals < ZOOM_REL * best)))
        pos = vals[vals >= ZOOM_REL * best]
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
        bound = case_bound(c)
        if bound is not None:
            ax.axvline(bound, **{**style.BOUND_LINE, "marker": None, "label": style.BOUND_LABEL})
            hi = max(hi, bound)
        pad = 0.06 * (hi - lo) if hi > lo else 0.01 * hi
        ax.set_xlim(lo - pad, hi + pad)
        ax.set_ylim(0, counts.max() * 1.15)
        hidden = f"{zero} at AESR 0" + (f",\n{low} below {ZOOM_REL:g} \u00d7 the best" if low else "")
        ax.set_title(f"({'abcdef'[j]}) T = {T_of(c):g} s, L = {fmt_L(L_of(c))}, {len(vals)} starts\n"
                     f"not shown: {hidden}")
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
            log.debug("figure %s skipped: %s", fn.__name__, exc)
    return made, skipped
