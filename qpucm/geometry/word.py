"""The letter strokes of the paper's word path "μRoCS" (Sec. 6.3, Fig. 14(a)).

This is a **reconstruction**. The paper only shows the word in a figure and gives no
coordinates; the glyphs below were designed for qpucm so that the word can be followed by a
tool tip without lifting the pen:

* every letter is drawn with straight strokes and polygonal arcs (sharp corners everywhere, as
  the paper says its word path is "discontinuous");
* consecutive letters are joined by short connecting strokes in the same plane, so the whole
  word is ONE continuous polyline;
* two letters need a retrace (a 180 degree turn on a stroke): the μ (its left stem and its
  right stem) and the C (its upper tip, so that the join from the o does not cut the C).

Coordinates are 2D ``(u, v)`` in units of the capital height (``v = 1`` is the top of R, C
and S; ``v = 0`` the baseline; lower-case letters are 0.6 high and the μ's descender goes down
to -0.35). ``u`` is the writing direction. The word is 3.8 units wide. :func:`outline` returns
the polyline; :func:`qpucm.geometry.paths.word_path` scales it and places it in 3D.
"""

from __future__ import annotations

import math

TEXT = "μRoCS"
"""The only text qpucm can write: the paper's word."""

WIDTH = 3.8
"""Width of the word, in capital heights (from the μ's stem to the S's upper tip)."""

DESCENDER = -0.35
"""Lowest ``v`` of the letters (the μ's descender), in capital heights."""

LEAD_IN_START = (WIDTH / 2.0, -0.55)
"""Where the optional lead-in stroke starts, (u, v) in capital heights: below the middle of
the word, under the letters, so that a word centred under the incision is entered without
crossing any letter."""

Point2 = tuple[float, float]


def _arc(cx: float, cy: float, rx: float, ry: float, a0: float, a1: float, n: int) -> list[Point2]:
    """``n + 1`` points on an elliptic arc from angle ``a0`` to ``a1`` (degrees, either sense)."""
    pts = []
    for i in range(n + 1):
        a = math.radians(a0 + (a1 - a0) * i / n)
        pts.append((cx + rx * math.cos(a), cy + ry * math.sin(a)))
    return pts


def _circle(cx: float, cy: float, r: float, a0: float, a1: float, n: int) -> list[Point2]:
    return _arc(cx, cy, r, r, a0, a1, n)


def _mu() -> list[Point2]:
    """μ: descender up to the x-height, back down to the bowl, bowl, right stem up, back down
    to the baseline (two retraces), then a tail along the baseline that joins the R."""
    pts: list[Point2] = [(0.0, DESCENDER), (0.0, 0.6)]
    pts += _arc(0.25, 0.15, 0.25, 0.15, 180.0, 360.0, 6)  # starts at (0, 0.15)
    pts += [(0.5, 0.6), (0.5, 0.0)]
    return pts


def _r() -> list[Point2]:
    """R: stem up from the baseline, bowl (clockwise), back to the stem, leg to the baseline."""
    pts: list[Point2] = [(0.8, 0.0), (0.8, 1.0)]
    pts += _circle(1.05, 0.75, 0.25, 90.0, -90.0, 6)  # (1.05, 1) ... (1.05, 0.5)
    pts += [(0.8, 0.5), (1.35, 0.0)]
    return pts


def _o() -> list[Point2]:
    """o: entered at its left, 1.25 clockwise turns, left at its top."""
    return _circle(1.8, 0.3, 0.3, 180.0, 180.0 - 450.0, 15)


def _c() -> list[Point2]:
    """C (open to the right): entered on its upper-left arc, clockwise up to the upper tip, then
    back counter-clockwise over the top and the left side down to the lower tip."""
    pts = _circle(2.7, 0.5, 0.5, 135.0, 45.0, 4)
    pts += _circle(2.7, 0.5, 0.5, 45.0, 315.0, 12)
    return pts


def _s() -> list[Point2]:
    """S, written backwards (from its lower tip) so that the join from the C is short: lower
    bowl counter-clockwise to the middle, upper bowl clockwise to the upper tip."""
    pts = _circle(3.55, 0.25, 0.25, 210.0, 450.0, 8)
    pts += _circle(3.55, 0.75, 0.25, 270.0, 30.0, 8)
    return pts


def outline(lead_in: bool = True) -> list[Point2]:
    """The word as one continuous polyline, (u, v) in capital heights, translated so that its
    first point is ``(0, 0)``.

    Args:
        lead_in: if True (default), the polyline starts at :data:`LEAD_IN_START` (below the
            middle of the word) with a connecting stroke to the bottom of the μ's descender;
            otherwise it starts at the bottom of the descender.

    Returns:
        List of ``(u, v)`` points; consecutive duplicates (where two strokes meet) are removed.
    """
    raw: list[Point2] = [LEAD_IN_START] if lead_in else []
    for letter in (_mu(), _r(), _o(), _c(), _s()):
        raw += letter
    pts: list[Point2] = []
    for p in raw:
        if not pts or math.hypot(p[0] - pts[-1][0], p[1] - pts[-1][1]) > 1e-9:
            pts.append(p)
    u0, v0 = pts[0]
    return [(u - u0, v - v0) for u, v in pts]
