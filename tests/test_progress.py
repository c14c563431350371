"""The CLI's progress bars draw what the library's callbacks report (on a terminal only)."""

from __future__ import annotations

import io
import math

from rich.console import Console

from diffsim._cli._progress import chain_bar, tune_bar
from identify.bayes._mcmc import ChainProgress


def _terminal() -> tuple[Console, io.StringIO]:
    out = io.StringIO()
    return Console(file=out, force_terminal=True, width=200), out


def test_chain_bar_shows_steps_acceptance_tau_and_the_learnt_auto_target():
    console, out = _terminal()
    with chain_bar(console) as update:  # the bar draws its last state on leaving
        update(ChainProgress(10, None, True, 0.31, math.nan))
    assert "target not known yet" in out.getvalue() and "tau -" in out.getvalue()
    console, out = _terminal()
    with chain_bar(console) as update:
        update(ChainProgress(100, 640, True, 0.33, 12.8))
    text = out.getvalue()
    assert "--steps auto: target 50 tau = 640" in text and "100/640" in text
    assert "acceptance 0.33" in text and "tau 12.8 steps" in text


def test_chain_bar_says_when_auto_waits_for_tau_to_settle():
    console, out = _terminal()
    with chain_bar(console) as update:
        update(ChainProgress(700, 640, True, 0.33, 12.8))
    assert "50 tau = 640 reached, tau settling" in out.getvalue()


def test_bars_are_off_where_not_enabled():
    console, out = _terminal()
    with chain_bar(console, enabled=False) as update, tune_bar(console, 5, False) as bar:
        assert update is None and bar is None
    assert out.getvalue() == ""


def test_tune_bar_shows_iterations_and_the_state():
    console, out = _terminal()
    with tune_bar(console, 5) as update:
        update(3, "rms error 3.2608 deg")
    text = out.getvalue()
    assert "3/5" in text and "rms error 3.2608 deg" in text
