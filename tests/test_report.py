"""report.html (mpc/report.py): the verdict first, every section in the contents, every figure
embedded with a caption, overruns flagged, no win below the noise, and the page as Chromium shows it."""

from __future__ import annotations

import base64
import dataclasses
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

from gravcomp.mpc.comparison import verdicts
from gravcomp.mpc.metrics import Spread, StepTimes
from gravcomp.mpc.report import VERDICT_ID, noise_floor_mm, overrun_line
from gravcomp.mpc.sweep import window
from gravcomp.mpc.workflow import rehearse
from tests.conftest import REPO

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
"""Debian's chromium (.ci/run installs it when it is missing)."""

SCREEN = (1280, 900)
"""The browser window the page is rendered in [px]."""

MIN_VIEWPORT_PX = 700
"""The viewport it leaves must be at least this high [px] (headless Chromium left 813 of 900)."""


class _Page(HTMLParser):
    """The page's sections (ids, in order), contents links, figures and their captions."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.links: list[str] = []
        self.images: dict[str, tuple[str, bytes]] = {}
        self.captions: list[str] = []
        self.external: list[str] = []
        self._caption: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a["id"])
        if tag == "a" and a.get("href", "").startswith("#"):
            self.links.append(a["href"][1:])
        for key in ("src", "href"):
            value = a.get(key) or ""
            if value and not value.startswith(("data:", "#")):
                self.external.append(value)
        if tag == "img":
            mime, data = a["src"].split(";base64,", 1)
            self.images[a["alt"]] = (mime, base64.b64decode(data))
        if tag == "figcaption":
            self._caption = []

    def handle_data(self, data):
        if self._caption is not None:
            self._caption.append(data)

    def handle_endtag(self, tag):
        if tag == "figcaption" and self._caption is not None:
            self.captions.append("".join(self._caption))
            self._caption = None


@pytest.fixture(scope="module")
def written(campaign, reference, tmp_path_factory):
    """The first 10 s rehearsed by the MPC and the PID, a stuck axis from 4 to 6 s, both animated."""
    result = rehearse(campaign, ["mpc", "pid"], faults=["stuck-axis@4:6"], reference=window(reference, 0.0, 10.0))
    out = tmp_path_factory.mktemp("report")
    told: list[tuple[int, int, str]] = []
    result.write(out, animate=True, progress=lambda done, total, what: told.append((done, total, what)))
    return out, result, told


def test_a_runs_texts_and_figures_written_apart_are_the_files_written_together(written, tmp_path) -> None:
    """write_rehearsal's two halves (side by side, each a part of its own) write the same files,
    byte for byte, as one call; and the outputs written side by side in two processes, figures
    apart from texts and check/ among them, are the ones written one by one (only report.html's
    timings may differ: it is compared without them)."""
    from gravcomp.mpc.outputs import write_rehearsal

    out, result, _ = written
    run = result.runs["mpc"]
    together, apart = tmp_path / "together", tmp_path / "apart"
    together.mkdir()
    apart.mkdir()
    write_rehearsal(run, together, result.verdict)
    write_rehearsal(run, apart, result.verdict, texts=True, figures=False)
    texts = sorted(p.name for p in apart.iterdir())
    assert texts == ["log.csv", "metrics.json", "report.md"]
    write_rehearsal(run, apart, result.verdict, texts=False, figures=True)
    names = sorted(p.name for p in together.iterdir())
    assert names == sorted(p.name for p in apart.iterdir()) and len(names) > len(texts)
    for name in names:
        assert (together / name).read_bytes() == (apart / name).read_bytes(), name
    side = tmp_path / "side"
    result.write(side, animate=True, jobs=2)
    for path in sorted(p for p in out.rglob("*") if p.is_file() and p.name != "report.html"):
        assert (side / path.relative_to(out)).read_bytes() == path.read_bytes(), path.relative_to(out)


def test_the_verdict_comes_first_and_the_contents_name_every_section(written) -> None:
    out, result, _ = written
    text = (out / "report.html").read_text()
    page = _Page()
    page.feed(text)
    assert page.sections[0] == VERDICT_ID
    assert page.links == page.sections[1:]
    assert page.sections[1:] == ["check", "controller-mpc", "controller-pid", "faults", "comparison", "animation",
                                 "provenance"]
    verdict = text[text.index(f'id="{VERDICT_ID}"'):text.index("</section>")]
    assert "Check: FEASIBLE" in verdict and "No collision" in verdict
    assert result.campaign.sha256 in text and result.campaign.name in text
    assert page.external == []   # nothing to fetch: readable offline


def test_every_figure_is_embedded_with_a_caption_that_says_what_to_look_at(written) -> None:
    out, _, _ = written
    page = _Page()
    page.feed((out / "report.html").read_text())
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.suffix in (".png", ".gif")}
    assert set(page.images) == on_disk
    for name in ("mpc", "pid"):   # every controller animated, each GIF embedded
        assert page.images[f"{name}/topview.gif"][0] == "data:image/gif"
    for name, (_, data) in page.images.items():
        assert data == (out / name).read_bytes(), name
    assert len(page.captions) == len(page.images)
    for caption in page.captions:
        name, what = caption.split(": ", 1)
        assert len(what) > 40 and name not in what, caption


def test_writing_tells_each_part_before_it_is_written(written) -> None:
    """The outputs' progress (``rehearse`` draws it as a bar): every part in order, counted."""
    _, _, told = written
    assert [what for _, _, what in told] == ["check/", "mpc/ (log.csv, figures)", "pid/ (log.csv, figures)",
                                           "the comparison", "mpc/topview.gif", "pid/topview.gif", "report.html"]
    assert [done for done, _, _ in told] == list(range(7)) and {total for _, total, _ in told} == {7}


def test_a_quiet_bar_draws_nothing_and_a_stage_draws_at_once() -> None:
    import io

    from gravcomp.pipeline.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Terminal()
    with Progress("check", stream, quiet=True) as bar:
        bar.stage(0, 2, "the plan")
        bar(1, 2)
    assert stream.getvalue() == ""
    with Progress("check", stream) as bar:
        bar.stage(1, 2, "the report and its figures")   # at once, no delay before it shows
        assert stream.getvalue().startswith("\rcheck [###############...............]  50% the report and its")
    assert stream.getvalue().endswith("\r")


def test_the_readme_lists_every_figure_with_its_caption() -> None:
    """Every captioned figure is in the README's Figures section with the caption the page shows."""
    from gravcomp.mpc import comparison, outputs
    from gravcomp.pipeline import feasibility_report, gravity_report, units_report

    text = (REPO / "README.md").read_text()
    figures = text[text.index("## Figures"):text.index("## Layout")]
    for captions in (outputs.CAPTIONS, comparison.CAPTIONS, feasibility_report.CAPTIONS, gravity_report.CAPTIONS,
                     units_report.CAPTIONS):
        for name, caption in captions.items():
            assert f"{name}`" in figures and caption in figures, name


def test_a_step_beyond_the_period_is_flagged(written) -> None:
    _, result, _ = written
    m = result.metrics["pid"]
    slow = dataclasses.replace(m, step_time_ms=StepTimes(p50=1.0, p99=9.0, max=77.8))
    assert overrun_line("pid", slow, 0.01, 3) == (
        f"STEP-TIME OVERRUN: pid's step took up to 77.80 ms, beyond the period T = 10 ms (3 of {m.steps} steps); "
        "on the rig it would miss its deadline.")
    assert overrun_line("pid", dataclasses.replace(m, step_time_ms=StepTimes(1.0, 9.0, 10.0)), 0.01, 0) is None


def test_the_noise_floor_is_three_sigmas_and_the_resolution(campaign) -> None:
    """By hand: 3 × 2 µm of noise and 1 µm of resolution (the default rig), the arm measured exactly."""
    assert noise_floor_mm(campaign) == pytest.approx(1e3 * (3 * 2e-6 + 1e-6), rel=1e-12)


def test_a_difference_below_the_plants_noise_is_not_a_win(written) -> None:
    """The PID given the MPC's tracking error plus half the noise floor in every trajectory: the MPC is
    said to be within the noise of it, not to beat it; twice the floor is a win again."""
    _, result, _ = written
    noise = noise_floor_mm(result.campaign)
    mpc = dataclasses.replace(result.metrics["mpc"], protective_stop=None)
    for gap, word in ((0.5 * noise, "within"), (2.0 * noise, "beats")):
        close = {k: Spread(max=v.max + gap, std=v.std) for k, v in mpc.tracking_error_mm.items()}
        other = dataclasses.replace(result.metrics["pid"], tracking_error_mm=close, protective_stop=None)
        lines = verdicts({"mpc": mpc, "pid": other}, noise)
        tracking = [line for line in lines if "track" in line]
        assert len(tracking) == 1
        if word == "within":
            assert tracking[0] == (f"The MPC and pid track within the plant's noise ({noise:.4f} mm) of each other in "
                                   "every trajectory: no win.")
        else:
            assert tracking[0] == "The MPC beats pid on max tracking error in every trajectory."


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine: `apt-get install chromium` "
                    "(.ci/run installs it) to render report.html headless")
def test_headless_chromium_loads_every_image_and_shows_the_verdict_first(written, tmp_path: Path) -> None:
    """The page as a browser renders it: every image decoded (naturalWidth > 0) and the verdict's box
    inside the first screen of a 1280 × 900 window."""
    out, _, _ = written
    probe = ("<script>window.addEventListener('load', () => {const all = [...document.images];"
             "const ok = all.filter(i => i.complete && i.naturalWidth > 0).length;"
             f"const v = document.getElementById('{VERDICT_ID}').getBoundingClientRect();"
             "document.title = `loaded ${ok} of ${all.length}; verdict ${Math.round(v.top)} to "
             "${Math.round(v.bottom)} of ${window.innerHeight}`;});</script>")
    page = tmp_path / "report.html"
    page.write_text((out / "report.html").read_text().replace("</body>", probe + "</body>"))
    done = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           f"--window-size={SCREEN[0]},{SCREEN[1]}", "--virtual-time-budget=20000", "--dump-dom",
                           page.as_uri()], capture_output=True, text=True, timeout=180, check=True)
    title = re.search(r"<title>(.*?)</title>", done.stdout)
    assert title is not None, done.stderr[-2000:]
    m = re.fullmatch(r"loaded (\d+) of (\d+); verdict (-?\d+) to (-?\d+) of (\d+)", title.group(1))
    assert m is not None, title.group(1)
    loaded, total, top, bottom, height = map(int, m.groups())
    expected = len([p for p in out.rglob("*") if p.suffix in (".png", ".gif")])
    assert loaded == total == expected
    assert 0 <= top < bottom <= height
    assert height >= MIN_VIEWPORT_PX   # a real first screen (the window less the browser's own bars)


def test_every_command_with_progress_takes_quiet(tmp_path: Path, capsys) -> None:
    """``-q`` / ``--quiet`` is an option of reference, check, place, rehearse and sweep; check runs with it."""
    from gravcomp.cli import build_parser, main

    parser = build_parser()
    for command in ("reference", "check", "place", "rehearse", "sweep"):
        assert parser.parse_args([command, "--quiet"]).quiet and parser.parse_args([command, "-q"]).quiet
    assert main(["check", "--quiet", "-o", str(tmp_path / "check")]) == 0
    assert capsys.readouterr().out.startswith("FEASIBLE")


def test_animate_names_a_controller_that_ran(tmp_path: Path, capsys) -> None:
    """``--animate pid`` when only the MPC is rehearsed: refused before any work, nothing written."""
    from gravcomp.cli import main

    out = tmp_path / "out"
    assert main(["rehearse", "--controllers", "mpc", "--animate", "pid", "-o", str(out)]) == 2
    assert capsys.readouterr().err.strip() == (
        "gravcomp: error: command line: --animate: one of the controllers rehearsed (mpc), got 'pid'")
    assert not out.exists()


def test_every_time_plot_has_one_figure_number_and_marks_the_fault(written) -> None:
    """Each controller's figures: one "Fig. N" each (none "Figs."), the stuck-axis window shaded on
    every time plot; Figs. 10–11 draw the reference solid and the rig dashed in its colour, the
    error on a second axis."""
    import matplotlib.pyplot as plt

    from gravcomp.mpc.outputs import _figures

    _, result, _ = written
    figs = _figures(result.runs["mpc"])
    try:
        numbers = []
        for name, fig in figs.items():
            title = fig.axes[0].get_title()
            if name.startswith("fig"):
                found = re.findall(r"Figs?\. (\d+)", title)
                assert len(found) == 1 and "Figs." not in title, (name, title)
                numbers.append(int(found[0]))
            if name != "fig12_xz.png" and name.startswith("fig"):   # time plots: the fault's window shaded
                assert any(p.get_facecolor()[:3] == (1.0, 0.6470588235294118, 0.0) for p in fig.axes[0].patches), name
        assert numbers == sorted(set(numbers))
        for name in ("fig10_x.png", "fig11_z.png"):
            ax, err = figs[name].axes
            lines = {line.get_label(): line for line in ax.get_lines()}
            for label, line in lines.items():
                if label.endswith(" rig"):
                    ref = lines[label.replace(" rig", " reference")]
                    assert line.get_linestyle() == "--" and ref.get_linestyle() == "-"
                    assert line.get_color() == ref.get_color()
            assert err.get_ylabel().startswith("error")
    finally:
        for fig in figs.values():
            plt.close(fig)


def test_the_compared_inputs_have_one_colour_per_controller(written) -> None:
    """inputs_compared.png: a panel per kind of axis, every line of a controller in its colour, the
    units told apart by line style."""
    import matplotlib.pyplot as plt

    from gravcomp.mpc.comparison import _figures

    _, result, _ = written
    figs = _figures(result.runs)
    try:
        fig = figs["inputs_compared.png"]
        assert len(fig.axes) == 3
        for ax in fig.axes:
            drawn = [line for line in ax.get_lines() if len(line.get_xdata()) > 1]
            assert len(drawn) == 2 * 3                     # two controllers, three units each
            colours = {line.get_color() for line in drawn}
            assert len(colours) == 2
            for colour in colours:
                assert len({line.get_linestyle() for line in drawn if line.get_color() == colour}) == 3
    finally:
        for fig in figs.values():
            plt.close(fig)
