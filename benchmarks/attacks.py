"""The attack set of issue 20, run against the CLI in one process: each class tried, and
counted handled when the command does what the standard asks (a refusal: exit 2, ONE stderr
line, no traceback, nothing written; a legitimate input: exit 0; never "internal error").

    PYTHONPATH=$PWD python benchmarks/attacks.py [--only SUBSTRING]

Prints one line per attack and the totals; exits 1 if any attack was not handled. Its files
live in one /tmp/diffsim-attacks-* folder, removed at the end (also on a failure, Ctrl-C or
SIGTERM). The slow
ones (an identify --mcmc to make a real MODEL.json, the report mutations) take a few minutes.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shlex
import shutil
import signal
import stat
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
import scipy.io

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from diffsim._cli import main  # noqa: E402
from diffsim._mcap import write_recording  # noqa: E402
from diffsim._recording import Channel, Recording, Trial  # noqa: E402

W = Path(tempfile.mkdtemp(prefix="diffsim-attacks-"))
RESULTS: list[tuple[str, bool, str]] = []


def cli(argv) -> tuple[int, str, str]:
    argv = shlex.split(argv) if isinstance(argv, str) else [str(a) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:  # argparse
            code = e.code
    if code in (130, 143):  # the CLI took a Ctrl-C or SIGTERM meant for this run: stop it
        raise SystemExit(code)
    return code, out.getvalue(), err.getvalue()


def attack(name: str, argv, expect: int = 2, check=None, outputs=()) -> None:
    """Run `argv`; handled if it exits `expect` (2: one line, no output written) and
    `check(code, out, err)` (if given) holds."""
    for o in outputs:
        Path(o).unlink(missing_ok=True)
    started = time.perf_counter()
    code, out, err = cli(argv)
    ok = code == expect and "Traceback" not in err and "internal error" not in err
    if expect == 2:
        ok = ok and err.count("\n") == 1 and not any(Path(o).exists() for o in outputs)
    if ok and check is not None:
        ok = bool(check(code, out, err))
    line = (err.strip().splitlines() or [""])[-1][:150]
    RESULTS.append((name, ok, line))
    print(
        f"{'ok  ' if ok else 'FAIL'} {name} [exit {code}, {time.perf_counter() - started:.1f} s] {line}"
    )


def recording(path, *, n=400, rate=1000.0, name="chirp", position=None, time_=None, unit="rad",
              torque=None, kind="chirp", metadata=None):  # fmt: skip
    t = np.arange(n) / rate if time_ is None else np.asarray(time_, float)
    u = np.sin(2 * np.pi * (2 + 20 * t / t[-1]) * t) if torque is None else torque
    q = np.cumsum(np.cumsum(u)) * 1e-6 if position is None else position
    ch = {"position": Channel(q, unit), "torque": Channel(u, "N m")}
    write_recording(path, Recording((Trial(name, kind, "rotary", t, ch, metadata=metadata or {}),)), force=True)  # fmt: skip
    return path


def model_file(path, **parameters):
    doc = {
        "version": 1,
        "joint": "rotary",
        "friction": "viscous",
        "parameters": {
            k: {"value": v} for k, v in ({"inertia": 0.01, "damping": 0.1} | parameters).items()
        },  # fmt: skip
        "controller": {"type": "pd", "sample_rate": 1000.0, "kp": 5.0, "kd": 0.05},
    }
    Path(path).write_text(json.dumps(doc))
    return path


def refused(fragment):
    return lambda code, out, err: fragment in err


def security(good, model):
    marker = W / "ran"
    planted = W / "planted"
    planted.mkdir()
    (planted / "pickle.py").write_text(f"open({str(marker)!r}, 'w').write('x')\n")
    scipy.io.savemat(planted / "DATA.mat", {"t": np.arange(50) / 100, "q": np.zeros(50) + 0.1})
    here = os.getcwd()
    os.chdir(planted)
    try:
        attack("MAT child imports pickle.py from the cwd", "import DATA.mat -o o.mcap --kind step --channel time=t --channel position=q", 0, lambda *a: not marker.exists())  # fmt: skip
    finally:
        os.chdir(here)
    null = W / "null"  # never the machine's /dev/null: a broken writer (as root) replaces it
    os.mknod(null, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    attack("-o a device node --force", f"export {good} -o {null} --force", 2, lambda *a: stat.S_ISCHR(os.stat(null).st_mode))  # fmt: skip
    fifo = W / "fifo"
    os.mkfifo(fifo)
    attack("-o FIFO --force", f"export {good} -o {fifo} --force", 2, lambda *a: stat.S_ISFIFO(os.stat(fifo).st_mode))  # fmt: skip
    link = W / "devlink"
    link.symlink_to(null)
    attack("-o symlink to /dev/null --force", f"export {good} -o {link} --force")
    target, link2 = W / "target.csv", W / "link.csv"
    target.write_text("old")
    link2.symlink_to(target)
    attack("-o symlink to a regular file --force", f"export {good} -o {link2} --force", 0, lambda c, o, e: link2.is_symlink() and target.read_text().startswith("time") and "points to" in e)  # fmt: skip
    attack("-o a directory --force", f"export {good} -o {W} --force")
    evil = "\x1b]0;owned\x07\x1b[31m[/]red"
    rec = recording(W / "evil.mcap", name=evil, metadata={"source": evil})
    attack("escape sequences and [/] in a trial name: inspect", f"inspect {rec}", 0, lambda c, o, e: "\x1b" not in o and "\x07" not in o)  # fmt: skip
    attack("escape sequences and [/] in a trial name: identify", f"identify {rec} --friction viscous -o {W / 'evil.json'} --force", 0, lambda c, o, e: "\x1b" not in o + e)  # fmt: skip
    pickled = W / "pickled.npz"
    np.savez(pickled, samples=np.array([{"a": 1}] * 4, dtype=object), names=np.array(["inertia"]))
    attack("pickle in a posterior .npz", f"tune {model} --task impedance --posterior {pickled} -o {W / 'g.json'} --maxiter 1", 2, refused("pickle"), [W / "g.json"])  # fmt: skip


def nesting_and_numbers(good, model):
    deep = "[" * 5000 + "]" * 5000
    for what, argv in (
        ("model", "passivity {f}"),
        ("gains", f"report {model} --gains {{f}} -o {W / 'r.html'}"),
    ):
        f = W / f"deep_{what}.json"
        f.write_text('{"version": 1, "parameters": ' + deep + "}")
        attack(f"deeply nested {what} JSON", argv.format(f=f), 2, refused("nested too deeply"))
    priors = W / "deep.toml"
    priors.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    attack("deeply nested priors TOML", f"identify {good} --friction viscous --mcmc --steps 10 --priors {priors} -o {W / 'p.json'}", 2, None, [W / "p.json"])  # fmt: skip
    attack("deeply nested --controller", ["import", W / "log.csv", "-o", W / "c.mcap", "--kind", "step", "--channel", "time=t", "--channel", "position=q", "--controller", '{"kp": ' + deep + "}"], 2, None, [W / "c.mcap"])  # fmt: skip
    attack("--controller with NaN", ["import", W / "log.csv", "-o", W / "c.mcap", "--kind", "step", "--channel", "time=t", "--channel", "position=q", "--controller", '{"type": "pd", "kp": NaN}'], 2, None, [W / "c.mcap"])  # fmt: skip
    big = W / "big.json"
    big.write_text(json.dumps({"version": 1, "joint": "rotary", "friction": "viscous", "parameters": {"inertia": {"value": 1}, "damping": {"value": 0.1}}}).replace('"value": 1}', '"value": ' + "9" * 400 + "}"))  # fmt: skip
    attack("400-digit integer in a model", f"passivity {big}")
    bigp = W / "big.toml"
    bigp.write_text("[inertia]\ndistribution = 'normal'\nmean = " + "9" * 400 + "\nstd = 1\n")
    attack("400-digit integer in priors", f"identify {good} --friction viscous --mcmc --steps 10 --priors {bigp} -o {W / 'p.json'}", 2, None, [W / "p.json"])  # fmt: skip
    for seed in ("-1", str(2**32)):
        attack(f"--seed {seed}", f"identify {good} --friction viscous --mcmc --steps 10 --seed {seed} -o {W / 's.json'}", 2, refused("--seed"), [W / "s.json"])  # fmt: skip


def mcap_metadata(good):
    from tests.bad_inputs.make_corpus import forge

    for name, doc in (("channels=5", {"channels": "5"}), ("unit=5", {"units": json.dumps({"position": 5, "torque": "N m"})}), ("metadata nested", {"metadata": "[" * 5000 + "]" * 5000})):  # fmt: skip
        f = W / "meta.mcap"
        f.write_bytes(forge(document=doc))
        attack(f"MCAP metadata {name}", f"inspect {f}", 2, refused("malformed metadata"))
    f = W / "bigint.mcap"
    rows = [{"t": k / 100, "position": 0.1, "torque": 0.0} for k in range(40)]
    rows[3] = json.dumps(rows[3]).replace("0.1", "9" * 400).encode()
    f.write_bytes(forge(rows=rows))
    attack("MCAP message with a 400-digit integer", f"inspect {f}", 2, refused("sample 3"))


def data_and_fits(good, model):
    t = np.arange(400) / 1000
    attack("identify: all-zero position", f"identify {recording(W / 'z.mcap', position=0 * t)} --friction viscous -o {W / 'z.json'}", 2, None, [W / "z.json"])  # fmt: skip
    attack("identify: position +-1e300", f"identify {recording(W / 'h.mcap', position=1e300 * np.sign(np.sin(50 * t) + 0.1))} --friction viscous -o {W / 'h.json'}", 2, None, [W / "h.json"])  # fmt: skip
    low = recording(W / "low.mcap", torque=1e-3 * np.sin(2 * np.pi * (1 + 20 * t) * t))
    attack("identify: a legitimate low-motion chirp", f"identify {low} --friction viscous -o {W / 'low.json'} --force", 0)  # fmt: skip
    for n in (50, 90, 127):
        attack(f"identify: {n}-sample trial", f"identify {recording(W / f'n{n}.mcap', n=n)} --friction viscous -o {W / f'n{n}.json'} --force", 0)  # fmt: skip
    from tests.bad_inputs.make_corpus import forge

    t300 = W / "t300.mcap"  # write_recording itself refuses such times: forged
    t300.write_bytes(forge(rows=[json.dumps({"t": k * 1e300, "position": 0.01 * np.sin(k), "torque": np.cos(k)}).encode() for k in range(400)]))  # fmt: skip
    attack("identify: t = k * 1e300 s", f"identify {t300} --friction viscous -o {W / 't.json'}", 2, None, [W / "t.json"])  # fmt: skip
    csv = W / "denormal.csv"
    csv.write_text("t,q\n" + "".join(f"{k * 5e-324!r},{0.01 * k}\n" for k in range(50)))
    attack("import: denormal time spacing", f"import {csv} -o {W / 'd.mcap'} --kind step --channel time=t --channel position=q", 2, None, [W / "d.mcap"])  # fmt: skip
    ms = W / "epoch_ms.csv"
    ms.write_text("t,q\n" + "".join(f"{1.7e12 + k},{0.01 * k}\n" for k in range(50)))
    attack("import: epoch-millisecond time column", f"import {ms} -o {W / 'ms.mcap'} --kind step --channel time=t --channel position=q --force", 0)  # fmt: skip
    latin = os.fsdecode(b"caf\xe9.csv")
    (W / latin).write_text("t,q\n" + "".join(f"{k / 100},{0.01 * k}\n" for k in range(50)))
    attack("import: a Latin-1 file name", ["import", W / latin, "-o", W / "latin.mcap", "--kind", "step", "--channel", "time=t", "--channel", "position=q", "--force"], 0)  # fmt: skip
    comma = W / "comma.csv"
    comma.write_text("".join(f"0,{k:03d}\n" for k in range(50)))
    attack("import: one column with decimal commas", f"import {comma} -o {W / 'comma.mcap'} --kind step --rate 100 --channel position=0", 2, None, [W / "comma.mcap"])  # fmt: skip
    for unit in ("N m", "parsec"):
        attack(f"import: position in {unit!r}", ["import", W / "log.csv", "-o", W / "u.mcap", "--kind", "step", "--channel", "time=t", "--channel", f"position=q:{unit}"], 2, None, [W / "u.mcap"])  # fmt: skip
    from tests.bad_inputs.make_corpus import forge

    shared = W / "shared.mcap"
    shared.write_bytes(forge(trials=2, document={"topic": "/trials/chirp"}))
    attack("MCAP: two trials on one topic", f"inspect {shared}", 2, refused("topic"))


def passivity_and_tune(good, model):
    for name, params in (("damping 1e300", {"damping": 1e300}), ("inertia 1e-300", {"inertia": 1e-300})):  # fmt: skip
        attack(f"passivity: {name}", f"passivity {model_file(W / 'pm.json', **params)}")
    attack("passivity: --rate 1e-9", f"passivity {model} --rate 1e-9")
    attack("passivity: --human-stiffness 1e308", f"passivity {model} --human-stiffness 1e308")
    attack("passivity: --delay of 10 000 samples", f"passivity {model} --delay 10")
    gravity = W / "gravity.npz"
    rng = np.random.default_rng(0)
    np.savez(gravity, samples=np.c_[0.01 + 1e-4 * rng.random(20), 0.1 + 1e-3 * rng.random(20), np.full(20, 1e300)], names=np.array(["inertia", "damping", "gravity"]))  # fmt: skip
    attack("tune --posterior: a column the model lacks", f"tune {model} --task impedance --posterior {gravity} -o {W / 'g.json'} --maxiter 1", 2, refused("gravity"), [W / "g.json"])  # fmt: skip
    dup = W / "dup.npz"
    np.savez(dup, samples=np.c_[0.01 + 1e-4 * rng.random(20), 0.1 + 1e-3 * rng.random(20), 0.2 + 1e-3 * rng.random(20)], names=np.array(["inertia", "damping", "damping"]))  # fmt: skip
    attack("tune --posterior: duplicated names", f"tune {model} --task impedance --posterior {dup} -o {W / 'g.json'} --maxiter 1", 2, refused("damping"), [W / "g.json"])  # fmt: skip
    attack("tune --duration 1e7", f"tune {model} --task impedance --duration 1e7 -o {W / 'g.json'} --maxiter 1", 2, None, [W / "g.json"])  # fmt: skip
    attack("tune --substeps 1e8", f"tune {model} --task impedance --substeps 100000000 -o {W / 'g.json'} --maxiter 1", 2, None, [W / "g.json"])  # fmt: skip
    attack("simulate --substeps 1e8", f"simulate --model {model} --trial step --substeps 100000000 -o {W / 's.mcap'}", 2, None, [W / "s.mcap"])  # fmt: skip
    two = recording(W / "two.mcap", n=2, time_=[0.0, 1e7], position=np.array([0.0, 0.1]), torque=np.zeros(2))  # fmt: skip
    attack("tune --reference: 2 samples over 1e7 s", f"tune {model} --task track --reference {two} -o {W / 'g.json'} --maxiter 1", 2, None, [W / "g.json"])  # fmt: skip
    million = W / "million.npz"
    np.savez(
        million, inertia=0.01 + 1e-4 * rng.random(10**6), damping=0.1 + 1e-3 * rng.random(10**6)
    )
    attack("tune --posterior of 1 M samples", f"tune {model} --task impedance --posterior {million} -o {W / 'g.json'} --maxiter 1", 2, None, [W / "g.json"])  # fmt: skip
    bomb = W / "bomb.npz"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("inertia.npy", "w", force_zip64=True) as f:
            header = io.BytesIO()
            np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (4 * 10**9 // 8,)})  # fmt: skip
            f.write(header.getvalue())
            zeros = bytes(2**24)
            for _ in range(4 * 10**9 // 2**24):
                f.write(zeros)
    attack(f"an .npz zip bomb ({bomb.stat().st_size / 1e6:.1f} MB)", f"tune {model} --task impedance --posterior {bomb} -o {W / 'g.json'} --maxiter 1", 2, refused("bomb"), [W / "g.json"])  # fmt: skip


def mcap_bombs():
    from mcap.writer import CompressionType, Writer

    f = W / "zstd_bomb.mcap"
    with open(f, "wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD, chunk_size=2**31)
        writer.start("diffsim", "attack")
        sid = writer.register_schema("s", "jsonschema", b"{}")
        cid = writer.register_channel("/trials/chirp", "json", sid)
        writer.add_message(cid, 0, b" " * (1500 * 2**20), 0, 0)
        writer.finish()
    attack(f"zstd MCAP bomb ({f.stat().st_size / 1e3:.0f} KB -> 1.5 GB)", f"inspect {f}", 2, refused("bomb"))  # fmt: skip
    f = W / "tiny_messages.mcap"
    with open(f, "wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD, chunk_size=2**26)
        writer.start("diffsim", "attack")
        sid = writer.register_schema("s", "jsonschema", b"{}")
        cid = writer.register_channel("/trials/chirp", "json", sid)
        for _ in range(10**7):
            writer.add_message(cid, 0, b"", 0, 0)
        writer.finish()
    attack(f"10 M tiny messages ({f.stat().st_size / 1e3:.0f} KB)", f"inspect {f}", 2)
    lying_frames()


def lying_frames():
    """Chunks whose zstd frame holds 50 MB more than their chunk record declares (the record's
    size and CRC are the true ones): mcap's own reader inflates what the frame holds."""
    import mcap.writer
    import zstandard

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import make_ros2_bag

    compress = zstandard.compress
    mcap.writer.zstandard.compress = lambda d: compress(d + bytes(50 * 10**6))
    try:
        rec = recording(W / "lying.mcap")
        bag = make_ros2_bag.write_bag(W / "lying_bag.mcap")
    finally:
        mcap.writer.zstandard.compress = compress
    attack("zstd frame holding 50 MB over its chunk's size", f"inspect {rec}", 2, refused("holds more than"))  # fmt: skip
    attack("ROS 2 bag: zstd frame over its chunk's size", f"import {bag} -o {W / 'b.mcap'} --kind chirp --channel position=/joint_states.position[knee]", 2, refused("holds more than"), [W / "b.mcap"])  # fmt: skip
    attack("ROS 2 bag bomb, inspect", f"inspect {bag}", 2, refused("holds more than"))


def run(only: str | None) -> int:
    good = recording(W / "good.mcap")
    model = model_file(W / "model.json")
    (W / "log.csv").write_text("t,q\n" + "".join(f"{k / 100},{0.01 * k}\n" for k in range(50)))
    for group in (security, nesting_and_numbers, mcap_metadata, data_and_fits, passivity_and_tune):
        if only is None or only in group.__name__:
            group(*((good,) if group is mcap_metadata else (good, model)))
    if only is None or only in "mcap_bombs":
        mcap_bombs()
    handled = sum(ok for _, ok, _ in RESULTS)
    print(f"\n{len(RESULTS)} attacks tried, {handled} handled, {len(RESULTS) - handled} not")
    return 0 if handled == len(RESULTS) else 1


def _remove_workspace(*_) -> None:
    """Remove W, whatever it holds (a FIFO, links, read-only files): also when an attack
    fails or the run is stopped (Ctrl-C, SIGTERM)."""
    os.chdir(Path(__file__).resolve().parents[1])  # never inside W while removing it
    shutil.rmtree(W, onerror=_writable_and_again)


def _writable_and_again(function, path, _) -> None:
    with contextlib.suppress(OSError):
        os.chmod(Path(path).parent, stat.S_IRWXU)
        os.chmod(path, stat.S_IRWXU)
        function(path)


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that `finally` runs
    parser = argparse.ArgumentParser()
    parser.add_argument("--only")
    only = parser.parse_args().only
    try:
        import jax

        jax.config.update("jax_enable_x64", True)
        code = run(only)
    finally:
        _remove_workspace()
    print(f"removed {W}")
    sys.exit(code)
