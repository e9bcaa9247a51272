"""Long time series drawn as their min/max envelope: figures of a whole campaign (tens of thousands
of samples per line) render several times faster and look the same, no peak lost."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.lines import Line2D

ENVELOPE_BINS = 2200
"""A time series longer than twice this is drawn as its min/max envelope over this many bins
(about twice the width in pixels of an 11-inch figure at 100 dpi): every bin's least and
largest sample, in time order, so that no peak disappears."""

PATH_BINS = 1100
"""A planar path (an x–z top view) longer than twice this keeps a sample each time its arc length
has grown by 1/PATH_BINS of its larger range: about half a pixel on a 7-inch figure at 100 dpi."""


def envelope(t: np.ndarray, y: np.ndarray, bins: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) of a series (K,) reduced to each of ``bins`` (default :data:`ENVELOPE_BINS`, read at
    the call) consecutive chunks' least and largest sample in time order (the first and last
    samples kept): the exact extremes of every chunk, at most ``2 bins + 2`` points. A series of at
    most ``2 bins`` samples is returned as it is."""
    bins = ENVELOPE_BINS if bins is None else bins
    t, y = np.asarray(t), np.asarray(y)
    n = len(y)
    if n <= 2 * bins:
        return t, y
    edges = np.linspace(0, n, bins + 1).astype(int)
    starts = edges[:-1]
    lo = np.fmin.reduceat(y, starts)          # NaN-ignoring: a chunk of NaN keeps its first and last samples
    hi = np.fmax.reduceat(y, starts)
    # where in each chunk its extremes are (the first occurrence)
    chunk = np.repeat(np.arange(bins), np.diff(edges))
    first = np.full(bins, n)
    at_lo = np.flatnonzero(y == lo[chunk])
    at_hi = np.flatnonzero(y == hi[chunk])
    i_lo, i_hi = first.copy(), first.copy()
    np.minimum.at(i_lo, chunk[at_lo], at_lo)
    np.minimum.at(i_hi, chunk[at_hi], at_hi)
    keep = np.unique(np.concatenate([[0, n - 1], i_lo[i_lo < n], i_hi[i_hi < n]]))
    return t[keep], y[keep]


def path_samples(x: np.ndarray, y: np.ndarray, bins: int | None = None) -> np.ndarray:
    """The samples (increasing indices) a planar path (K,) each is drawn with: those where its arc
    length enters a new step of ``δ = span / bins`` (span: the larger of the x and y ranges;
    ``bins`` default :data:`PATH_BINS`, read at the call), and the first, last and extreme samples.
    Every sample lies within δ of the last one kept at or before it (its arc length from there is
    less than δ), and the axes' limits stay the same. A path of at most ``2 bins`` samples, or with
    a non-finite sample, keeps every sample."""
    bins = PATH_BINS if bins is None else bins
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = len(x)
    if n <= 2 * bins or not (np.isfinite(x).all() and np.isfinite(y).all()):
        return np.arange(n)
    span = max(np.ptp(x), np.ptp(y))
    if span == 0.0:
        return np.array([0, n - 1])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    step = np.floor(arc * (bins / span))
    new = np.flatnonzero(np.diff(step) > 0) + 1
    return np.unique(np.concatenate([[0, n - 1], new, [np.argmin(x), np.argmax(x), np.argmin(y), np.argmax(y)]]))


def path_envelope(x: np.ndarray, y: np.ndarray, bins: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of a planar path (K,) each at its :func:`path_samples` (as given where those are all)."""
    keep = path_samples(x, y, bins)
    return (x, y) if len(keep) == len(x) else (np.asarray(x)[keep], np.asarray(y)[keep])


BAND_TRAVEL = 20.0
"""A long series whose envelope travels (``Σ |Δy|`` over its points) at least this many times its
range is drawn as a band (:func:`plot_series`): noise, whose envelope is a zig-zag filling the band
between each bin's extremes at two points a pixel [-]."""

BAND_ALPHA = 0.4
"""A band of a series drawn dashed or dotted is filled at this opacity (a solid one fully), so that
it stays apart from the solid lines beside it, as the broken zig-zag did [-]."""


def envelope_band(t: np.ndarray, y: np.ndarray, bins: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(t_b, low, high)`` (bins + 2,) of a long noisy series (K,): each of ``bins`` (default
    :data:`ENVELOPE_BINS`) consecutive chunks' least and largest sample at its middle sample's
    time, between the first and the last sample (both kept, as a band of zero width); the same
    chunks and extremes as :func:`envelope`. None where the series is drawn as a line: at most
    ``2 bins`` samples, a non-finite one, or an envelope travelling less than :data:`BAND_TRAVEL`
    times its range (a curve, not noise)."""
    bins = ENVELOPE_BINS if bins is None else bins
    t, y = np.asarray(t), np.asarray(y, dtype=float)
    n = len(y)
    if n <= 2 * bins or not np.isfinite(y).all():
        return None
    span = float(np.ptp(y))
    _, ye = envelope(t, y, bins)
    if span == 0.0 or float(np.abs(np.diff(ye)).sum()) < BAND_TRAVEL * span:
        return None
    edges = np.linspace(0, n, bins + 1).astype(int)
    starts = edges[:-1]
    middle = (starts + edges[1:] - 1) // 2
    low = np.minimum.reduceat(y, starts)
    high = np.maximum.reduceat(y, starts)
    return (np.concatenate([[t[0]], t[middle], [t[-1]]]), np.concatenate([[y[0]], low, [y[-1]]]),
            np.concatenate([[y[0]], high, [y[-1]]]))


def plot_series(ax: Axes, t: np.ndarray, y: np.ndarray, **style: Any) -> Line2D:
    """Draw the series ``y`` (K,) over ``t`` (K,) on ``ax`` with the line ``style`` (matplotlib's
    ``plot`` keywords); return the line the legend shows.

    A curve is drawn as its :func:`envelope`. Noise (:func:`envelope_band`) is drawn as the band
    between each bin's least and largest sample, filled (at :data:`BAND_ALPHA` for a dashed or
    dotted line) and outlined in the line's colour, width and style: the pixels its zig-zag covers at two points
    a pixel, every extreme kept, in a fraction of the time (Agg strokes a zig-zag of 4,400 points
    spanning the band in 0.1 s a line). The returned line carries the label and style, and no data.
    """
    band = envelope_band(t, y)
    if band is None:
        line, = ax.plot(*envelope(t, y), **style)
        return line
    line, = ax.plot([], [], **style)          # the legend's entry, in the colour the cycle gives it
    from matplotlib.colors import to_rgba

    solid = line.get_linestyle() in ("-", "solid")
    tb, low, high = band
    ax.fill_between(tb, low, high, facecolor=to_rgba(line.get_color(), 1.0 if solid else BAND_ALPHA),
                    edgecolor=line.get_color(), linewidth=line.get_linewidth(), linestyle=line.get_linestyle())
    return line
