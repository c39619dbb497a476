"""Plain-text log-axis labels (smms.analysis.ticks): the same ticks and values as matplotlib's
mathtext labels, no mathtext left on any figure the report or ``smms run --out`` saves."""

from __future__ import annotations

import math
import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
from matplotlib.ticker import FormatStrFormatter, LogFormatterSciNotation  # noqa: E402

from smms.analysis.ticks import PlainLogFormatter, plain_log_ticks, to_plain  # noqa: E402

_FROM_SUPERSCRIPT = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")


def _value_of_plain(label: str) -> float:
    mant, _, power = label.rpartition("×")
    base, exp = re.match(r"^([0-9.]+)([⁰¹²³⁴⁵⁶⁷⁸⁹⁻]+)$", power).groups()
    return (float(mant) if mant else 1.0) * float(base) ** int(exp.translate(_FROM_SUPERSCRIPT))


def _value_of_mathtext(label: str) -> float:
    m = re.match(r"^\$\\mathdefault\{(?:([0-9.]+)\\times)?([0-9.]+)\^\{(-?\d+)\}\}\$$", label)
    mant, base, exp = m.groups()
    return (float(mant) if mant else 1.0) * float(base) ** int(exp)


@pytest.mark.parametrize("label,plain", [
    (r"$\mathdefault{10^{-3}}$", "10⁻³"),
    (r"$\mathdefault{10^{0}}$", "10⁰"),
    (r"$\mathdefault{10^{12}}$", "10¹²"),
    (r"$\mathdefault{2\times10^{-2}}$", "2×10⁻²"),
    (r"$\mathdefault{-1}$", "−1"),
    ("", ""),
    (r"$x^2$", r"$x^2$"),  # not a log label: kept
])
def test_to_plain(label, plain):
    assert to_plain(label) == plain


@pytest.mark.parametrize("ylim", [(1e-6, 10.0), (0.1, 0.5), (2e-3, 7e-3)])
def test_same_ticks_and_values_as_matplotlib(ylim):
    """Over many decades, one decade and less than one (minor labels shown), every label
    means the number matplotlib's own label means, at the same tick."""
    for plain in (False, True):
        fig, ax = plt.subplots()
        ax.semilogy([1, 2], list(ylim))
        ax.set_ylim(*ylim)
        if plain:
            plain_log_ticks(fig)
        fig.canvas.draw()
        labels = {k: [(t.get_position()[1], t.get_text()) for t in getattr(
            ax, f"get_y{k}ticklabels")()] for k in ("", "minor")}
        if not plain:
            ref = labels
        else:
            got = labels
        plt.close(fig)
    for kind in ("", "minor"):
        assert [p for p, _ in got[kind]] == [p for p, _ in ref[kind]]
        shown = [(a, b) for (_, a), (_, b) in zip(ref[kind], got[kind], strict=True) if a]
        assert all(not b.startswith("$") for _, b in shown)
        for a, b in shown:
            assert math.isclose(_value_of_plain(b), _value_of_mathtext(a), rel_tol=1e-12), (a, b)
    assert any(b for _, b in got[""]), "no labels drawn"


def test_only_default_log_formatters_are_replaced():
    fig, (a1, a2) = plt.subplots(1, 2)
    a1.loglog([1, 10], [1, 10])
    a2.semilogy([1, 10], [1, 10])
    a2.yaxis.set_major_formatter(FormatStrFormatter("%.0e"))
    plain_log_ticks(fig)
    assert isinstance(a1.xaxis.get_major_formatter(), PlainLogFormatter)
    assert isinstance(a1.yaxis.get_minor_formatter(), PlainLogFormatter)
    assert isinstance(a2.yaxis.get_major_formatter(), FormatStrFormatter)
    assert type(a2.yaxis.get_minor_formatter()) is PlainLogFormatter
    assert not isinstance(a2.xaxis.get_major_formatter(), LogFormatterSciNotation)  # linear
    plt.close(fig)
