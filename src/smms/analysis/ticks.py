"""Log-axis tick labels as plain text (``10⁻³``, ``2×10⁻³``) instead of mathtext.

Matplotlib labels a log axis with mathtext strings (``$\\mathdefault{10^{-3}}$``). Each distinct
label is parsed by pyparsing once per resolution and output (PNG at 110 dpi, SVG at 72), and
the parse cache holds 50 entries, so a report of some 70 figures parsed ~940 labels:
22 % of its time (a profile of ``smms reproduce --tiny``). The same labels as Unicode
superscripts are plain text: no parse, the same reading.

:func:`plain_log_ticks` swaps the formatter of every log axis of a figure whose formatter is
matplotlib's default; a label it does not recognise is kept as matplotlib made it.
"""

from __future__ import annotations

import copy
import re
from typing import Any

from matplotlib.ticker import LogFormatterSciNotation

__all__ = ["PlainLogFormatter", "plain_log_ticks", "to_plain"]

_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
#: ``$\mathdefault{[M\times]B^{E}}$``, as LogFormatterSciNotation writes its labels
_MATHTEXT = re.compile(r"^\$\\mathdefault\{(?:(?P<mant>[0-9.]+)\\times\s*)?"
                       r"(?P<base>[0-9.e]+)\^\{(?P<exp>-?[0-9]+)\}\}\$$")
_PLAIN_NUMBER = re.compile(r"^\$\\mathdefault\{(?P<num>-?[0-9.]+)\}\$$")


def to_plain(label: str) -> str:
    """``label`` (a LogFormatterSciNotation string) as plain text; unchanged if unknown.

    Examples
    --------
    >>> to_plain(r"$\\mathdefault{10^{-3}}$"), to_plain(r"$\\mathdefault{2\\times10^{-2}}$")
    ('10⁻³', '2×10⁻²')
    """
    m = _MATHTEXT.match(label)
    if m is not None:
        power = m["base"] + m["exp"].translate(_SUPERSCRIPT)
        return f"{m['mant']}×{power}" if m["mant"] else power
    m = _PLAIN_NUMBER.match(label)
    return m["num"].replace("-", "−") if m is not None else label


class PlainLogFormatter(LogFormatterSciNotation):
    """Matplotlib's log-axis formatter with its labels through :func:`to_plain`."""

    def __call__(self, x: float, pos: Any = None) -> str:
        return to_plain(super().__call__(x, pos))


def _plain_copy(f: LogFormatterSciNotation) -> PlainLogFormatter:
    """``f`` with all its settings (base, thresholds, axis), labelling in plain text."""
    g = copy.copy(f)
    g.__class__ = PlainLogFormatter  # a subclass without state of its own
    return g


def plain_log_ticks(fig: Any) -> None:
    """Give every log axis of ``fig`` that uses matplotlib's default formatters the
    :class:`PlainLogFormatter` (major and minor; other formatters are left alone)."""
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for get, put in ((axis.get_major_formatter, axis.set_major_formatter),
                             (axis.get_minor_formatter, axis.set_minor_formatter)):
                f = get()
                if type(f) is LogFormatterSciNotation:
                    put(_plain_copy(f))
