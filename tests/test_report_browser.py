"""The report in a real headless browser (Debian's chromium): its figures decode and it is not
blank. Skips, saying so, where no chromium is installed."""

import re
import shutil
import subprocess

import numpy as np
import pytest

from diffsim._cli import main

from .test_report import write_model

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium on PATH (apt-get install -y chromium; .ci/run does)"
)


def _chromium(profile, *arguments, timeout=90) -> subprocess.CompletedProcess:
    command = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        f"--user-data-dir={profile}",
        *arguments,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    directory = tmp_path_factory.mktemp("browser")
    path, figures = write_model(directory)
    out = directory / "report.html"
    assert main(["report", str(path), "-o", str(out)]) == 0
    return out, figures


def test_every_figure_decodes_in_the_browser(report, tmp_path):
    out, figures = report
    # The page's own script counts the images with naturalWidth > 0 once loaded.
    result = _chromium(
        tmp_path / "profile", "--virtual-time-budget=10000", "--dump-dom", out.as_uri()
    )
    check = re.search(r'id="render-check" data-images="(\d+)" data-rendered="(\w+)"', result.stdout)
    assert check, f"no render check in the DOM: {result.stderr[-2000:]}"
    assert int(check.group(1)) == figures
    assert check.group(2) == str(figures)


def test_screenshot_is_not_blank(report, tmp_path):
    from matplotlib.image import imread

    out, _ = report
    shot = tmp_path / "shot.png"
    result = _chromium(
        tmp_path / "profile",
        f"--screenshot={shot}",
        "--window-size=1200,3000",
        "--hide-scrollbars",
        out.as_uri(),
    )
    assert shot.exists(), result.stderr[-2000:]
    pixels = imread(shot)[..., :3]
    assert pixels.shape[:2] == (3000, 1200)
    # Figures and tables: many distinct colours, a good share of non-white pixels.
    non_white = np.mean(np.any(pixels < 0.9, axis=-1))
    colours = len(np.unique((pixels * 255).astype(np.uint8).reshape(-1, 3), axis=0))
    assert non_white > 0.05 and colours > 200


def test_a_broken_figure_is_counted_as_not_rendered(report, tmp_path):
    """The check can fail: of one good and one corrupt PNG, the browser decodes one."""
    from tune.report import Image, Section, render

    out, _ = report
    good = re.search(r'src="data:image/png;base64,([^"]+)"', out.read_text()).group(1)
    import base64

    page = tmp_path / "broken.html"
    page.write_text(
        render(
            "broken",
            [Section("s", [Image(base64.b64decode(good)), Image(b"\x89PNG\r\n\x1a\nnot a png")])],
        )
    )
    result = _chromium(
        tmp_path / "profile", "--virtual-time-budget=10000", "--dump-dom", page.as_uri()
    )
    check = re.search(r'data-images="(\d+)" data-rendered="(\w+)"', result.stdout)
    assert check.groups() == ("2", "1")
