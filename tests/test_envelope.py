"""The min/max envelope long time series are drawn with (pipeline/envelope.py)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.pipeline.envelope import envelope


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000), bins=st.integers(1, 400),
       levels=st.integers(2, 1000))
def test_every_chunks_extremes_are_kept_at_their_times(seed: int, n: int, bins: int, levels: int) -> None:
    """Brute force over each chunk: its least and largest sample are in the envelope at their own
    times (ties included: values drawn from few levels), the first and last samples too, times
    strictly increasing, at most 2 bins + 2 points; a series of at most 2 bins samples unchanged."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.001, 0.02, n))
    y = rng.integers(0, levels, n) * 1e-3
    te, ye = envelope(t, y, bins)
    if n <= 2 * bins:
        assert te is t and ye is y
        return
    assert len(te) <= 2 * bins + 2 and np.all(np.diff(te) > 0)
    kept = dict(zip(te.tolist(), ye.tolist(), strict=True))
    assert kept[t[0]] == y[0] and kept[t[-1]] == y[-1]
    edges = np.linspace(0, n, bins + 1).astype(int)
    for a, b in itertools.pairwise(edges):
        lo, hi = a + int(np.argmin(y[a:b])), a + int(np.argmax(y[a:b]))
        assert kept[t[lo]] == y[lo] and kept[t[hi]] == y[hi]
    assert ye.max() == y.max() and ye.min() == y.min()


def test_a_series_with_gaps_keeps_its_finite_extremes() -> None:
    """NaN samples (a chunk of them, and scattered ones) are not extremes; the finite ones are kept."""
    t = np.arange(1000.0)
    y = np.sin(t / 50.0)
    y[100:300] = np.nan
    y[::97] = np.nan
    te, ye = envelope(t, y, 50)
    assert np.nanmax(ye) == np.nanmax(y) and np.nanmin(ye) == np.nanmin(y)
    assert np.all(np.diff(te) > 0) and te[0] == 0.0 and te[-1] == 999.0
