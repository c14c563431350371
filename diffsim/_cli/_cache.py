"""The persistent compilation cache of the `diffsim` commands that run JAX programs.

A command compiles its programs (seconds on a small CPU) for every new shape of its data; JAX's
persistent cache keeps them on disk, so a later process with the same shapes loads them
instead. One mechanism for every such command: the core CLI adds `--no-compilation-cache` to
each subcommand whose module says `COMPILES = True` and sets the cache up before it runs. A
process setting, made by the CLI for its own run, never by importing the library.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

FLAG = "--no-compilation-cache"
OFF = ("0", "off", "false", "no")
ON = ("1", "on", "true", "yes")


def add_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        FLAG,
        action="store_true",
        help="do not keep compiled programs between runs (also: DIFFSIM_COMPILATION_CACHE=0; "
        "the cache is $XDG_CACHE_HOME/diffsim/jax, or DIFFSIM_COMPILATION_CACHE=DIR)",
    )


def folder(disabled: bool = False) -> Path | None:
    """Where the cache lives for this run (None: off), from DIFFSIM_COMPILATION_CACHE
    (0/off: off; DIR: there) and XDG_CACHE_HOME (default ~/.cache), without making it."""
    setting = os.environ.get("DIFFSIM_COMPILATION_CACHE", "")
    if disabled or setting.lower() in OFF:
        return None
    if setting and setting.lower() not in ON:
        return Path(setting).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "diffsim" / "jax"


def compilation_cache(disabled: bool = False) -> Path | None:
    """The folder of JAX's persistent compilation cache for this run, set up (None: off).

    A folder that cannot be made leaves it off (the run is only slower). Nothing is evicted (a
    bound on its size needs the `filelock` package); a Stribeck fit adds some 0.2 MB, the main
    job some 20 MB, and the folder may be deleted at any time.
    """
    import jax

    where = folder(disabled)
    if where is None:
        return None
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(where))
    # Every program, not only those over a second: a command compiles some 20, most of them small.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return where
