"""Live progress bars for long commands (rich, on a terminal only); the library reports
through callbacks and knows nothing of them.

- `chain_bar(console)`: MCMC steps, rate, ETA, acceptance and tau; under `--steps auto` the
  target (50 tau) as the chain learns it.
- `tune_bar(console, total)`: optimiser iterations with what the optimiser says of itself
  (the objective; the constraint violation where it reports one).
Off a terminal (a log file, CI) they show nothing: the commands' own lines say enough there.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


def _bar(console: Console, *fields: str) -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        *(TextColumn(f"{{task.fields[{f}]}}") for f in fields),
        console=console,
    )


def _rate(bar: Progress, task_id) -> str:
    task = next(t for t in bar.tasks if t.id == task_id)
    speed = task.speed  # per second, over rich's recent window
    return "-/s" if not speed else f"{speed:.3g}/s"


@contextlib.contextmanager
def chain_bar(console: Console, enabled: bool = True) -> Iterator[Callable | None]:
    """A callback for `identify.bayes._mcmc.ChainProgress` drawing a bar (None when not enabled:
    the sampler then logs its checkpoints instead)."""
    if not enabled:
        yield None
        return
    with _bar(console, "chain") as bar:
        task = bar.add_task("mcmc", total=None, rate="", chain="")

        def update(p) -> None:
            tau = "tau -" if not math.isfinite(p.tau) else f"tau {p.tau:.1f} steps"
            description, total = "mcmc", p.target
            if p.auto and p.target is None:
                description = "mcmc, --steps auto: target not known yet"
            elif p.auto and p.target > p.step:
                description = f"mcmc, --steps auto: target 50 tau = {p.target}"
            elif p.auto:
                description = f"mcmc, --steps auto: 50 tau = {p.target} reached, tau settling"
                total = None
            bar.update(
                task,
                completed=p.step,
                total=total,
                description=description,
                chain=f"acceptance {p.acceptance:.2f}  {tau}",
            )
            bar.update(task, rate=f"{_rate(bar, task)} steps")

        yield update


@contextlib.contextmanager
def tune_bar(console: Console, total: int, enabled: bool = True) -> Iterator[Callable | None]:
    """A callback `(iteration, state)` drawing a bar of the optimiser's iterations, `state`
    saying where it stands (the objective, the constraint violation); None when not enabled."""
    if not enabled:
        yield None
        return
    with _bar(console, "state") as bar:
        task = bar.add_task("tune", total=total, rate="", state="")

        def update(iteration: int, state: str) -> None:
            bar.update(task, completed=iteration, state=state)
            bar.update(task, rate=f"{_rate(bar, task)} it")

        yield update
