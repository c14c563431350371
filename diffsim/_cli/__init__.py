"""The `diffsim` console script.

Each subcommand lives in its own module exposing `HELP`, `add_arguments(parser)`,
`run(args) -> int` and `COMPILES` (whether it runs JAX programs, default False; those get the
persistent compilation cache and `--no-compilation-cache`, `_cache.py`); those modules import
numpy, JAX and the science packages inside `run`, so `diffsim --help` and a subcommand load
only what they need.

The core's own subcommands are listed here. The packages above the core (identify, tune)
register theirs in the entry-point group `diffsim.commands` (pyproject.toml), so nothing under
`diffsim/` imports them: the layers point one way and the CLI stays one program.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import warnings

from .._interrupt import Terminated, raise_terminated
from . import _cache

GROUP = "diffsim.commands"

# The core's subcommands: name -> module.
CORE = {
    "import": "diffsim._cli.import_log",
    "inspect": "diffsim._cli.inspect",
    "export": "diffsim._cli.export",
    "simulate": "diffsim._cli.simulate",
}
# The order of `--help`: the data flow (DESIGN.md). Registered commands not named here follow.
ORDER = ("import", "inspect", "export", "simulate", "identify", "report", "passivity", "tune")
# Library errors name parameters (`InputError(..., parameter="window")`); the CLI shows the flag.
# A parameter is the flag of the argument whose `dest` has its name (`bootstrap_block` ->
# `--bootstrap-block`); this table holds only the library names that differ from a dest.
FLAGS: dict[str, str] = {}


def commands() -> dict[str, str]:
    """name -> module of every subcommand: the core's and those registered in `GROUP`."""
    from importlib.metadata import entry_points

    found = dict(CORE)
    for entry in entry_points(group=GROUP):
        found.setdefault(entry.name, entry.value)
    rank = {name: i for i, name in enumerate(ORDER)}
    return dict(sorted(found.items(), key=lambda item: rank.get(item[0], len(rank))))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="diffsim",
        description="Differentiable actuator and leg simulator: import logs, identify, tune.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    found = commands()
    if found.keys() == CORE.keys():  # the install's metadata predates the group
        print(
            f"diffsim: no subcommands registered in the entry-point group {GROUP!r}: "
            "reinstall the package (pip install -e .) to get identify, report, passivity, tune",
            file=sys.stderr,
        )
    for name, module_name in found.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name != module_name:
                raise
            continue  # a subcommand not built yet
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        # A registered module without COMPILES runs no JAX program of its own (or predates it).
        compiles = bool(getattr(module, "COMPILES", False))
        if compiles:
            _cache.add_argument(p)
        p.set_defaults(_run=module.run, _compiles=compiles, _flags=flags(p))
    return parser


def flags(parser: argparse.ArgumentParser) -> dict[str, str]:
    """parameter name -> the flag that sets it in this (sub)command: each option's `dest`
    (its longest spelling), then `FLAGS`."""
    found = {
        action.dest: max(action.option_strings, key=len)
        for action in parser._actions  # argparse keeps no public list of a parser's options
        if action.option_strings and action.dest != "help"
    }
    return found | FLAGS


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .._errors import InputError, SimulationError
    from ._text import printable

    def say(what: str, text: object) -> None:
        print(f"diffsim {args.command}: {what}{printable(text)}", file=sys.stderr)

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if issubclass(category, DeprecationWarning | PendingDeprecationWarning | ImportWarning):
            shown(message, category, filename, lineno, file, line)  # for developers, not users
        elif not issubclass(category, RuntimeWarning):  # numpy's "invalid value": the NaN
            say("warning: ", message)  # is caught where it would be written or printed

    shown, warnings.showwarning = warnings.showwarning, show
    terminate = _on_sigterm()
    try:
        if args._compiles:  # before the command's first compilation (it imports JAX)
            _cache.compilation_cache(args.no_compilation_cache)
        return int(args._run(args) or 0)
    except (InputError, SimulationError) as e:  # a diverged simulation: the model's values
        say("error: ", e.render(args._flags))
        return 2
    except Terminated as e:
        say("terminated", f": {e}" if e.args else "")
        return 128 + signal.SIGTERM
    except KeyboardInterrupt as e:  # one line: what was saved, if anything (its message)
        say("interrupted", f": {e}" if e.args else "")
        return 130
    except MemoryError:
        say("error: ", "out of memory: an input or option asks for more than this machine has")
        return 2
    except Exception as e:  # noqa: BLE001 - a bug of ours: one line, never a traceback
        where = _where(e)
        say(
            "internal error: ",
            f"{type(e).__name__}: {e}{where}. This is a bug in diffsim, not in your input; "
            "please report it with the command line (DIFFSIM_TRACEBACK=1 shows the traceback)",
        )
        if os.environ.get("DIFFSIM_TRACEBACK"):
            raise
        return 1
    finally:
        warnings.showwarning = shown
        if terminate is not None:
            signal.signal(signal.SIGTERM, terminate)


def _on_sigterm():
    """Raise `Terminated` on SIGTERM; the handler it replaced (None off the main thread)."""

    try:
        return signal.signal(signal.SIGTERM, raise_terminated)
    except ValueError:  # not the main thread: leave signals alone
        return None


def _where(e: BaseException) -> str:
    """' (at file.py:line)' of the innermost frame of ours: enough to find the bug."""
    import traceback

    frames = [f for f in traceback.extract_tb(e.__traceback__) if "site-packages" not in f.filename]
    return f" (at {os.path.basename(frames[-1].filename)}:{frames[-1].lineno})" if frames else ""


if __name__ == "__main__":
    sys.exit(main())
