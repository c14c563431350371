"""The `diffsim` commands' persistent compilation cache (diffsim/_cli/_cache.py).

Where it lives (the user's cache dir, XDG), how it is turned off, that every command running
JAX programs offers the same opt-out, and that a second process loads what the first compiled
instead of compiling again (JAX's own cache-hit events counted in the child processes).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from diffsim._cli import _parser
from diffsim._cli._cache import compilation_cache
from tests.conftest import readme_knee_model

ROOT = Path(__file__).resolve().parents[1]
KNEE = readme_knee_model()

# One command in a fresh process, JAX's compilation-cache events counted.
_COUNTING = """
import json, sys
import jax.monitoring
counts = {}
jax.monitoring.register_event_listener(
    lambda event, **_: counts.__setitem__(event, counts.get(event, 0) + 1))
from diffsim._cli import main
code = main(sys.argv[1:])
print("EVENTS " + json.dumps({k.rsplit("/", 1)[-1]: v for k, v in counts.items()
                              if "compilation_cache" in k}))
sys.exit(code)
"""


def test_the_cache_goes_under_the_users_cache_dir_and_can_be_turned_off(tmp_path, monkeypatch):
    import jax

    updates = {}
    monkeypatch.setattr(jax.config, "update", lambda name, value: updates.__setitem__(name, value))
    monkeypatch.delenv("DIFFSIM_COMPILATION_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    folder = compilation_cache()
    assert folder == tmp_path / "xdg" / "diffsim" / "jax" and folder.is_dir()
    assert updates["jax_compilation_cache_dir"] == str(folder)
    assert updates["jax_persistent_cache_min_compile_time_secs"] == 0.0
    updates.clear()
    monkeypatch.setenv("DIFFSIM_COMPILATION_CACHE", str(tmp_path / "elsewhere"))
    assert compilation_cache() == tmp_path / "elsewhere"
    for off in ("0", "off"):
        updates.clear()
        monkeypatch.setenv("DIFFSIM_COMPILATION_CACHE", off)
        assert compilation_cache() is None and not updates
    monkeypatch.delenv("DIFFSIM_COMPILATION_CACHE")
    updates.clear()
    assert compilation_cache(disabled=True) is None and not updates  # --no-compilation-cache
    blocked = tmp_path / "file"
    blocked.write_text("")
    monkeypatch.setenv("DIFFSIM_COMPILATION_CACHE", str(blocked / "jax"))  # cannot be made
    assert compilation_cache() is None and not updates


@pytest.mark.parametrize("command", ["simulate", "identify", "passivity", "tune", "report"])
def test_every_command_that_compiles_has_the_same_opt_out(command):
    args = _parser().parse_args([command, *_MINIMAL[command], "--no-compilation-cache"])
    assert args._compiles and args.no_compilation_cache


@pytest.mark.parametrize("command", ["import", "inspect", "export"])
def test_commands_without_jax_programs_do_not_touch_it(command):
    assert not _parser().parse_args([command, *_MINIMAL[command]])._compiles
    with pytest.raises(SystemExit):  # an option they do not have
        _parser().parse_args([command, *_MINIMAL[command], "--no-compilation-cache"])


_MINIMAL = {
    "simulate": ["--trial", "chirp", "-o", "x.mcap"],
    "identify": ["r.mcap", "--friction", "coulomb", "-o", "m.json"],
    "passivity": ["m.json", "--rate", "1000", "--kp", "1", "--kd", "0"],
    "tune": ["m.json", "--rate", "1000", "--task", "track", "-o", "g.json"],
    "report": ["m.json", "-o", "r.html"],
    "import": ["log.csv", "-o", "r.mcap", "--kind", "chirp", "--channel", "position=p"],
    "inspect": ["r.mcap"],
    "export": ["r.mcap", "-o", "x.csv"],
}


def _run(tmp_path, cache, *args):
    env = dict(os.environ, DIFFSIM_COMPILATION_CACHE=cache, PYTHONPATH=str(ROOT))
    done = subprocess.run(
        [sys.executable, "-c", _COUNTING, *args],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    line = next(x for x in done.stdout.splitlines() if x.startswith("EVENTS "))
    return json.loads(line.removeprefix("EVENTS "))


def test_a_second_process_loads_the_programs_the_first_compiled(tmp_path):
    model = tmp_path / "knee.json"
    model.write_text(json.dumps(KNEE))
    cache = tmp_path / "cache"
    simulate = ["simulate", "--model", str(model), "--trial", "chirp", "--duration", "0.5"]
    first = _run(tmp_path, str(cache), *simulate, "-o", "a.mcap")
    written = sorted(p.name for p in cache.iterdir())
    assert first.get("cache_misses", 0) >= 1 and not first.get("cache_hits")
    assert len(written) >= first["cache_misses"]  # one entry per compiled program
    second = _run(tmp_path, str(cache), *simulate, "-o", "b.mcap")
    assert second.get("cache_hits") == first["cache_misses"] and not second.get("cache_misses")
    assert sorted(p.name for p in cache.iterdir()) == written  # nothing compiled anew
