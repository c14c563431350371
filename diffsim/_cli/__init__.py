"""The `diffsim` console script.

Each subcommand lives in its own module exposing `HELP`, `add_arguments(parser)` and
`run(args) -> int`; those modules import numpy, JAX and the science packages inside `run`, so
`diffsim --help` and a subcommand load only what they need.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> module, in the order of the data flow (DESIGN.md).
COMMANDS = {
    "import": "diffsim._cli.import_log",
    "inspect": "diffsim._cli.inspect",
    "export": "diffsim._cli.export",
    "simulate": "diffsim._cli.simulate",
    "identify": "diffsim._cli.identify",
    "report": "diffsim._cli.report",
    "passivity": "diffsim._cli.passivity",
    "tune": "diffsim._cli.tune",
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="diffsim",
        description="Differentiable actuator and leg simulator: import logs, identify, tune.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name != module_name:
                raise
            continue  # a subcommand not built yet
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .._errors import InputError, SimulationError

    try:
        return int(args._run(args) or 0)
    except (InputError, SimulationError) as e:  # a diverged simulation: the model's values
        print(f"diffsim {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # one line: what was saved, if anything (its message)
        saved = f": {e}" if e.args else ""
        print(f"diffsim {args.command}: interrupted{saved}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
