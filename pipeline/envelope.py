"""Long time series drawn as their min/max envelope: figures of a whole campaign (tens of thousands
of samples per line) render several times faster and look the same, no peak lost."""

from __future__ import annotations

import numpy as np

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
