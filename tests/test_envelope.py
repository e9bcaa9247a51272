"""Faster outputs with the same content: the min/max envelope and the path samples long series are
drawn with (pipeline/envelope.py), PNGs drawn once, CSV rows formatted in blocks (pipeline/files.py)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.pipeline.envelope import envelope, envelope_band, path_envelope, path_samples, plot_series

ROUNDING = 1e-12
"""Relative rounding allowed on a path's arc length and span (sums of thousands of steps) [-]."""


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


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4000), bins=st.integers(1, 300),
       still=st.floats(0.0, 0.9))
def test_every_path_sample_is_within_a_step_of_the_last_one_kept(seed: int, n: int, bins: int,
                                                                 still: float) -> None:
    """Brute force over a random walk that stands still at a share of its samples: every sample is
    within δ = span / bins of the last kept sample at or before it, the kept samples are the path's
    own in order with its first, last and extreme samples; a path of at most 2 bins samples unchanged."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 1e-3, (n, 2)) * (rng.uniform(size=(n, 1)) >= still)
    x, y = np.cumsum(steps[:, 0]), np.cumsum(steps[:, 1])
    at = path_samples(x, y, bins)
    xe, ye = path_envelope(x, y, bins)
    if n <= 2 * bins:
        assert xe is x and ye is y and np.array_equal(at, np.arange(n))
        return
    span = max(np.ptp(x), np.ptp(y))
    assert np.all(np.diff(at) > 0) and at[0] == 0 and at[-1] == n - 1
    assert np.array_equal(xe, x[at]) and np.array_equal(ye, y[at])
    assert xe.min() == x.min() and xe.max() == x.max() and ye.min() == y.min() and ye.max() == y.max()
    kept = np.zeros(n, dtype=bool)
    kept[at] = True
    last = np.maximum.accumulate(np.where(kept, np.arange(n), 0))   # the last kept at or before each
    gap = np.hypot(x - x[last], y - y[last])
    assert gap.max() <= span / bins * (1 + ROUNDING) + ROUNDING * span


def test_a_path_with_a_gap_or_standing_still() -> None:
    """A non-finite sample: the path is drawn as it is; a path that never moves: its two ends."""
    x = np.linspace(0.0, 1.0, 5000)
    y = x.copy()
    y[10] = np.nan
    xe, ye = path_envelope(x, y, 100)
    assert xe is x and ye is y
    xe, ye = path_envelope(np.ones(5000), np.zeros(5000), 100)
    assert len(xe) == 2


def test_a_figure_is_drawn_once_and_gives_the_same_png() -> None:
    """``png_bytes`` (the layout engine tight_layout leaves dropped) writes the very bytes a plain
    ``savefig`` at its compression does, the same pixels as savefig's default compression, and draws
    the figure once where savefig draws it twice."""
    import io

    import matplotlib
    from PIL import Image

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gravcomp.pipeline.files import png_bytes

    def figure() -> tuple[object, list[int]]:
        fig, ax = plt.subplots(figsize=(6, 3))
        t = np.linspace(0.0, 10.0, 500)
        ax.plot(t, np.sin(t), label="sin")
        ax.legend()
        ax.set(xlabel="t [s]", title="a figure")
        fig.tight_layout()
        draws: list[int] = []
        fig.canvas.mpl_connect("draw_event", lambda _: draws.append(1))
        return fig, draws

    from gravcomp.pipeline.files import PNG_COMPRESS_LEVEL

    fig, plain_draws = figure()
    plain, default = io.BytesIO(), io.BytesIO()
    fig.savefig(plain, format="png", dpi=80, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    fig.savefig(default, format="png", dpi=80)
    plt.close(fig)
    fig, once_draws = figure()
    once = png_bytes(fig, dpi=80)
    plt.close(fig)
    assert once == plain.getvalue()
    pixels = [np.asarray(Image.open(io.BytesIO(data))) for data in (once, default.getvalue())]
    assert pixels[0].shape == pixels[1].shape and np.array_equal(*pixels)
    # savefig drew it twice a call (matplotlib 3.11); png_bytes once
    assert len(once_draws) == 1 and len(plain_draws) >= 2


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 300), cols=st.integers(1, 12), block=st.integers(1, 64),
       fmt=st.sampled_from(["%.10g", "%.12g", "%.17g"]))
def test_csv_lines_are_the_lines_savetxt_writes(seed: int, rows: int, cols: int, block: int, fmt: str) -> None:
    """The block-formatted CSV rows equal ``np.savetxt``'s, byte for byte, over blocks of any size
    (values across magnitudes, signed zeros, integers; constant columns of a number, of 0.0, of
    −0.0, of 0.0 and −0.0 mixed, of NaN and of infinities, which are written into the template)."""
    import io

    from gravcomp.pipeline import files

    rng = np.random.default_rng(seed)
    table = rng.normal(size=(rows, cols)) * 10.0 ** rng.integers(-12, 12, (rows, cols))
    table[rng.uniform(size=table.shape) < 0.1] = -0.0
    table[rng.uniform(size=table.shape) < 0.1] = 3.0
    constants = (1.5e-7, 0.0, -0.0, np.nan, np.inf, -np.inf, 2.0)
    for j in range(cols):
        kind = rng.integers(0, len(constants) + 3)
        if kind < len(constants):
            table[:, j] = constants[kind]
        elif kind == len(constants):          # zeros of both signs: not one string, not constant
            table[:, j] = np.where(rng.uniform(size=rows) < 0.5, 0.0, -0.0)
    buf = io.StringIO()
    np.savetxt(buf, table, delimiter=",", fmt=fmt)
    old = files.CSV_BLOCK_ROWS
    files.CSV_BLOCK_ROWS = block
    try:
        lines = files.csv_lines(table, fmt)
    finally:
        files.CSV_BLOCK_ROWS = old
    assert lines == buf.getvalue().splitlines()


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4000), bins=st.integers(1, 300), noise=st.floats(0.0, 1.0))
def test_a_band_holds_every_chunks_extremes(seed: int, n: int, bins: int, noise: float) -> None:
    """Brute force over each chunk of a ramp plus noise, wherever a band is drawn: its low and high
    are the chunk's least and largest sample, at its middle sample's time, between the first and
    the last samples; never for a series of at most 2 bins samples."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.001, 0.02, n))
    y = np.linspace(0.0, 1.0, n) + noise * rng.normal(size=n)
    band = envelope_band(t, y, bins)
    if n <= 2 * bins:
        assert band is None
    if band is None:
        return
    tb, low, high = band
    edges = np.linspace(0, n, bins + 1).astype(int)
    assert len(tb) == len(low) == len(high) == bins + 2
    assert (tb[0], low[0], high[0], tb[-1], low[-1], high[-1]) == (t[0], y[0], y[0], t[-1], y[-1], y[-1])
    for b, (lo, hi) in enumerate(itertools.pairwise(edges)):
        assert low[b + 1] == y[lo:hi].min() and high[b + 1] == y[lo:hi].max()
        assert tb[b + 1] == t[(lo + hi - 1) // 2]


def test_only_noise_is_a_band() -> None:
    """Known answers: white noise, and noise on a slow curve, are bands; a ramp, a slow sine, a
    curve with noise far below a pixel, a short series and one with a NaN are lines."""
    rng = np.random.default_rng(5)
    t = np.arange(33_000) * 0.01
    curve = np.sin(t / 40.0)
    assert envelope_band(t, rng.normal(size=t.size)) is not None
    assert envelope_band(t, curve + 0.3 * rng.normal(size=t.size)) is not None
    for line in (t.copy(), curve, curve + 1e-6 * rng.normal(size=t.size), curve[:4000]):
        assert envelope_band(t[:len(line)], line) is None
    nan = rng.normal(size=t.size)
    nan[100] = np.nan
    assert envelope_band(t, nan) is None


def test_noise_is_drawn_as_a_band_that_keeps_its_peaks_and_a_curve_as_its_envelope() -> None:
    """plot_series: a long noisy series becomes a filled band whose data limits are the series'
    extremes (no peak lost), with a legend line of the label, colour and style and no data (dotted:
    a translucent fill); a curve is the envelope's line, as before."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(3)
    t = np.arange(33_000) * 0.01
    noisy = 1e-3 * rng.normal(size=t.size)
    curve = np.sin(t / 30.0)
    fig, ax = plt.subplots()
    try:
        line = plot_series(ax, t, noisy, color="C2", lw=0.5, ls=":", label="error")
        assert line.get_label() == "error" and line.get_linestyle() == ":" and len(line.get_xdata()) == 0
        (band,) = ax.collections
        assert band.get_facecolor()[0][3] < 1.0 and band.get_linestyle()[0][1] is not None   # dashes: dotted
        assert ax.dataLim.y0 == noisy.min() and ax.dataLim.y1 == noisy.max()
        assert ax.dataLim.x0 == t[0] and ax.dataLim.x1 == t[-1]
        drawn = plot_series(ax, t, curve, lw=1.0, label="curve")
        te, ye = envelope(t, curve)
        np.testing.assert_array_equal(drawn.get_xdata(), te)
        np.testing.assert_array_equal(drawn.get_ydata(), ye)
        assert len(ax.collections) == 1
    finally:
        plt.close(fig)
