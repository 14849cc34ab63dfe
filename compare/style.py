"""One visual language for every figure of ``compare``.

Meaning is fixed across figures:

=====================  ==================================================================
colour                 the scheme (``SCHEME_COLOR``; Okabe-Ito, safe for colour blindness)
line style + marker    the backend (``BACKEND_LINE``); the certified bound is ``BOUND_LINE``
panel                  the blocklength L when several L are compared side by side
shade                  L when several L are overlaid in one axes (``shade``, fig5 only)
=====================  ==================================================================

Figures are drawn at print size (``ONE_COLUMN`` = 3.5 in, ``TWO_COLUMN`` = 7.16 in, the IEEE
column widths) with every font at ``FONT_PT`` >= 8 pt, so what is readable on the PNG at 100 %
is readable in the paper; :func:`save` writes each figure as PNG (300 dpi) and PDF.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

ONE_COLUMN = 3.5    # [in] IEEE single column
TWO_COLUMN = 7.16   # [in] IEEE double column
FONT_PT = 8.0       # [pt] every text at print size
DPI = 300           # PNG resolution [dots per inch]

SCHEME_COLOR = {"jtpo": "#0072B2", "poft": "#D55E00", "ftp-inf": "#009E73"}
SCHEME_LABEL = {"jtpo": "JTPO", "poft": "POFT", "ftp-inf": "FTP-Inf"}
BACKEND_LINE = {
    "nlp": {"linestyle": "-", "marker": "o", "markerfacecolor": "none"},
    "sca": {"linestyle": "--", "marker": "s", "markerfacecolor": "none"},
    "global": {"linestyle": "-.", "marker": "^", "markerfacecolor": "none"},
}
BACKEND_LABEL = {"nlp": "NLP", "sca": "SCA", "global": "global"}
# drawing order where curves coincide: the proposed scheme on top, FTP-Inf underneath
SCHEME_ZORDER = {"jtpo": 2.6, "poft": 2.4, "ftp-inf": 2.2}
BOUND_LINE = {"color": "black", "linestyle": ":", "linewidth": 1.3, "marker": "_", "markersize": 7, "zorder": 4}
BOUND_LABEL = "certified bound"
_OTHER_BACKEND = {"linestyle": "-.", "marker": "^", "markerfacecolor": "none"}

RC = {
    "font.size": FONT_PT, "axes.titlesize": FONT_PT, "axes.labelsize": FONT_PT,
    "xtick.labelsize": FONT_PT, "ytick.labelsize": FONT_PT, "legend.fontsize": FONT_PT,
    "figure.titlesize": FONT_PT, "legend.title_fontsize": FONT_PT,
    "lines.linewidth": 1.0, "lines.markersize": 3.5, "axes.linewidth": 0.6,
    "grid.linewidth": 0.4, "grid.alpha": 0.35, "axes.grid": True,
    "legend.frameon": False, "legend.handlelength": 2.6,
    "pdf.fonttype": 42,  # TrueType in the PDF: text stays text for the publisher
    "savefig.dpi": DPI,
}


def apply() -> None:
    """Set the rcParams of ``RC`` (called by every figure function)."""
    plt.rcParams.update(RC)


def scheme_label(scheme: str) -> str:
    return SCHEME_LABEL.get(scheme, scheme)


def line(scheme: str, backend: str, n_points: int | None = None, n_marks: int = 8) -> dict:
    """Keyword arguments of ``Axes.plot`` for one (scheme, backend) series, with its label.

    With ``n_points`` (a long series), about ``n_marks`` markers, at positions staggered per
    (scheme, backend) so that coinciding curves show every marker."""
    kw = {"color": SCHEME_COLOR.get(scheme, "0.4"), **BACKEND_LINE.get(backend, _OTHER_BACKEND),
          "zorder": SCHEME_ZORDER.get(scheme, 2.0) + (0.05 if backend == "sca" else 0.0),
          "label": f"{scheme_label(scheme)} ({BACKEND_LABEL.get(backend, backend)})"}
    if n_points:
        step = max(1, n_points // n_marks)
        k = list(SCHEME_COLOR).index(scheme) * 2 + (backend == "sca") if scheme in SCHEME_COLOR else 0
        kw["markevery"] = (k * step // 6 % step, step)
    return kw


def bound_line() -> dict:
    return {**BOUND_LINE, "label": BOUND_LABEL}


def shade(scheme: str, i: int, n: int) -> str:
    """The ``i``-th of ``n`` shades of the scheme's colour, light to dark (one per L)."""
    base = mcolors.to_rgb(SCHEME_COLOR.get(scheme, "0.4"))
    if n <= 1:
        return mcolors.to_hex(base)
    # mix with white (light, i = 0) down to a darkened base (i = n - 1)
    t = i / (n - 1)
    mix = 0.55 * (1 - t)
    dark = 0.35 * t
    rgb = [(c * (1 - mix) + mix) * (1 - dark) for c in base]
    return mcolors.to_hex(rgb)


def percent_log_axis(ax) -> None:
    """A log y axis in % with plain tick labels (0.1, 1, 10 rather than 10^-1 ...)."""
    import math

    from matplotlib.ticker import FuncFormatter

    def minor(y, _):   # 2 and 5 times a power of ten, so a span of under a decade still reads
        return f"{y:.10g}" if y > 0 and round(y / 10 ** math.floor(math.log10(y)), 6) in (2.0, 5.0) else ""

    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:.10g}"))
    ax.yaxis.set_minor_formatter(FuncFormatter(minor))


def wrap(text: str, width_in: float) -> str:
    """``text`` wrapped to a line width of ``width_in`` inches at FONT_PT."""
    import textwrap

    return textwrap.fill(text, width=max(20, int(width_in * 72 / (0.55 * FONT_PT))))


def figure(width: float, height: float, nrows: int = 1, ncols: int = 1, **kw):
    """``plt.subplots`` at print size [in], with the style applied; axes always 2-D."""
    apply()
    return plt.subplots(nrows, ncols, figsize=(width, height), squeeze=False, **kw)


def save(fig, out: Path, stem: str, made: list) -> None:
    """Write ``stem.png`` and ``stem.pdf`` into ``out`` (each atomically) and close ``fig``."""
    out = Path(out)
    for ext in ("png", "pdf"):
        fd, tmp = tempfile.mkstemp(dir=out, prefix=f".{stem}.", suffix=f".tmp.{ext}")
        os.close(fd)
        try:
            # no creation date in the PDF, so a replot of the same data is the same file
            fig.savefig(tmp, format=ext, dpi=DPI, metadata={"CreationDate": None} if ext == "pdf" else None)
            os.chmod(tmp, 0o644)
            os.replace(tmp, out / f"{stem}.{ext}")
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        made.append(f"{stem}.{ext}")
    plt.close(fig)
