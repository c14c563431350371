"""Write the bad-input corpus: small broken logs, recordings, model, gains and sample files.

    /work/venv/bin/python tests/bad_inputs/make_corpus.py

rewrites every file here and `cases.json`, the manifest `tests/test_bad_inputs.py` runs: per
file, which readers take it (`reader`: log, mcap, model, gains, posterior), the arguments a
log import needs, the exit code, and the fragments its one stderr line must hold (what is
wrong and where: channel/column/variable/parameter, row/line/sample). Each file is a few kB.

Every MCAP here is either a byte-level corruption of a valid diffsim recording (truncation,
one flipped bit) or a well-formed MCAP file (valid CRCs) whose content is wrong: a schema that
is not the trial's, a missing channel, NaN, repeated or decreasing time, too few samples, ...
"""

from __future__ import annotations

import io
import json
import math
import sys
from pathlib import Path

import numpy as np
import scipy.io
from mcap.writer import CompressionType, Writer

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))  # the repo, when run as a script

from diffsim._mcap import write_recording  # noqa: E402
from diffsim._recording import Channel, Recording, Trial  # noqa: E402

CASES: list[dict] = []
SAMPLES = 40  # 0.39 s at 100 Hz
TIME = np.arange(SAMPLES) / 100.0
POSITION = 0.5 * np.sin(2 * np.pi * 2.0 * TIME)
TORQUE = 0.1 * np.cos(2 * np.pi * 2.0 * TIME)


def case(name: str, data: bytes | str, reader: str, *expect: str, **extra) -> None:
    """Write `name` and note how it must be refused (exit 2 unless `exit` is given)."""
    (HERE / name).write_bytes(data.encode() if isinstance(data, str) else data)
    CASES.append({"file": name, "reader": reader, "expect": list(expect), **extra})


# -- text and MAT logs --------------------------------------------------------------------------

LOG = ["--channel", "time=t", "--channel", "position=q"]


def csv(rows, header="t,q") -> str:
    return header + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows)


def good_rows():
    return [[f"{t:.3f}", f"{q:.6f}"] for t, q in zip(TIME, POSITION, strict=True)]


def log_cases_issue_20() -> None:
    # Times in 1e-323 s steps (denormal: a rate of 1e323 Hz) and in 1e300 s steps.
    rows = [[repr(k * 5e-324), f"{q:.6f}"] for k, q in enumerate(POSITION)]
    case("denormal_time.csv", csv(rows), "log", "column 0 ('t')", "sample rate of", args=LOG)
    rows = [[repr(k * 1e300), f"{q:.6f}"] for k, q in enumerate(POSITION)]
    case("time_1e300.csv", csv(rows), "log", "column 0 ('t')", "1e-300 Hz", args=LOG)
    comma = "".join(f"0,{round(abs(q) * 1000):03d}\n" for q in POSITION)  # one column, "0,479"
    case("decimal_comma.csv", comma, "log", "line 1", "decimal comma", args=["--rate", "100", "--channel", "position=0"])  # fmt: skip


def log_cases() -> None:
    def with_cell(row, column, value):
        rows = good_rows()
        rows[row][column] = value
        return csv(rows)

    # Line numbers are the file's: the header is line 1, data row k is line k + 2.
    case(
        "nan.csv", with_cell(7, 1, "nan"), "log", "column 1 ('q')", "line 9", "not finite", args=LOG
    )
    case(
        "inf.csv",
        with_cell(3, 1, "-inf"),
        "log",
        "column 1 ('q')",
        "line 5",
        "not finite",
        args=LOG,
    )
    case("not_a_number.csv", with_cell(12, 1, "0.1.2"), "log", "column 1 ('q')", "line 14", "'0.1.2' is not a number", args=LOG)  # fmt: skip
    case("empty_cell.csv", with_cell(5, 0, ""), "log", "column 0 ('t')", "line 7", "'' is not a number", args=LOG)  # fmt: skip
    case("duplicate_time.csv", with_cell(10, 0, f"{TIME[9]:.3f}"), "log", "column 0 ('t')", "line 12", "does not strictly increase", args=LOG)  # fmt: skip
    case("decreasing_time.csv", with_cell(20, 0, "0.001"), "log", "column 0 ('t')", "line 22", "does not strictly increase", args=LOG)  # fmt: skip
    case("header_only.csv", "t,q\n", "log", "a header row but no data rows", args=LOG)
    case("empty.csv", "", "log", "no data", args=LOG)
    case("comments_only.csv", "# bench 2\n\n# no samples\n", "log", "no data", args=LOG)
    case("one_row.csv", csv(good_rows()[:1]), "log", "1 sample(s); a trial needs 2", args=LOG)
    rows = good_rows()
    rows[15].append("9")
    case("ragged.csv", csv(rows), "log", "line 17", "3 column(s), but line 2 has 2", args=LOG)
    case("binary.csv", bytes(range(256)) * 4, "log", "cannot read as text", args=LOG)
    case("latin1.csv", csv(good_rows()).replace("t,q", "t,\u00b0").encode("latin-1"), "log", "cannot read as text", args=LOG)  # fmt: skip
    case("missing_column.csv", csv(good_rows()), "log", "no column 'torque'", "columns: t, q", args=[*LOG, "--channel", "torque=torque"])  # fmt: skip
    big = [[t, "1e300"] for t, _ in good_rows()]
    case("overflow.csv", csv(big), "log", "column 1 ('q')", "line 2", "overflow", args=["--channel", "time=t", "--channel", "position=q*1e10"])  # fmt: skip
    # Warned, not refused: the import goes on, and says where.
    gap = good_rows()
    del gap[17:22]  # five samples dropped after t = 0.16 s
    case("gap.csv", csv(gap), "log", "column 0 ('t')", "a gap of 0.06 s", "between line 18 (t = 0.16 s) and line 19", exit=0, args=LOG)  # fmt: skip
    degrees = [[f"{t:.3f}", f"{90 * math.sin(2 * math.pi * t):.4f}"] for t in TIME]
    case("degrees_range.csv", csv(degrees), "log", "position", "degrees?", "position=q:deg", exit=0, args=LOG)  # fmt: skip
    step = 360 / 4096  # a 4096-count encoder logged in degrees
    steps = [[f"{t:.3f}", repr(round(10 * math.sin(2 * math.pi * t) / step) * step)] for t in TIME]
    case("degrees_steps.csv", csv(steps), "log", "position", "steps of 0.0878906", "degrees?", exit=0, args=LOG)  # fmt: skip


def mat(**variables) -> bytes:
    f = io.BytesIO()
    scipy.io.savemat(f, variables)
    # The 116-byte header text holds the creation time; a fixed one keeps the corpus stable.
    return b"MATLAB 5.0 MAT-file, diffsim bad-input corpus".ljust(116) + f.getvalue()[116:]


def mat_cases() -> None:
    q = POSITION.copy()
    q[11] = np.nan
    case("nan.mat", mat(t=TIME, q=q), "log", "variable 'q'", "sample 11", "not finite", args=LOG)
    q = POSITION.copy()
    q[30] = np.inf
    case("inf.mat", mat(t=TIME, q=q), "log", "variable 'q'", "sample 30", "not finite", args=LOG)
    case("string_variable.mat", mat(t=TIME, q="position"), "log", "variable 'q'", "not a numeric vector", args=LOG)  # fmt: skip
    case("matrix.mat", mat(t=TIME, q=np.ones((4, 10))), "log", "variable 'q'", "shape (4, 10)", "not a numeric vector", args=LOG)  # fmt: skip
    case("complex.mat", mat(t=TIME, q=POSITION + 1j), "log", "variable 'q'", "complex128", args=LOG)  # fmt: skip
    case("zero_length.mat", mat(t=np.zeros(0), q=np.zeros(0)), "log", "variable 't'", "not a numeric vector", args=LOG)  # fmt: skip
    case("lengths.mat", mat(t=TIME, q=POSITION[:25]), "log", "position (variable 'q') has 25 samples", "time (variable 't') has 40", args=LOG)  # fmt: skip
    t = TIME.copy()
    t[8] = t[7]
    case("duplicate_time.mat", mat(t=t, q=POSITION), "log", "variable 't'", "sample 8", "does not strictly increase", args=LOG)  # fmt: skip
    case("missing_variable.mat", mat(t=TIME, q=POSITION), "log", "no variable 'qm'", "variables: q, t", args=["--channel", "time=t", "--channel", "position=qm"])  # fmt: skip
    case("unknown_scale.mat", mat(t=TIME, q=POSITION), "log", "torque", "scale 'gtau' is neither a number nor a scalar variable", args=[*LOG, "--channel", "torque=q*gtau"])  # fmt: skip
    good = mat(t=TIME, q=POSITION)
    case("truncated.mat", good[: len(good) // 2], "log", "not a MAT file scipy can read", args=LOG)
    # The complex flag of 't' set, with no imaginary part: scipy's C reader segfaults on it
    # (scipy 1.17), which must end in a message, not a crash of diffsim.
    flagged = bytearray(good)
    flagged[128 + 8 + 8 + 1] |= 0x08  # header, miMATRIX tag, array-flags tag; the flags byte
    case("complex_flag.mat", bytes(flagged), "log", "not a MAT file scipy can read", args=LOG)
    case("not_mat.mat", csv(good_rows()), "log", "not a MAT file scipy can read", args=LOG)


# -- recordings (MCAP) --------------------------------------------------------------------------


def good_recording() -> bytes:
    channels = {"position": Channel(POSITION, "rad"), "torque": Channel(TORQUE, "N m")}
    trial = Trial("chirp", "chirp", "rotary", TIME, channels, {"source": "corpus"})
    path = HERE / ".good.mcap"
    write_recording(path, Recording((trial,)), force=True)
    data = path.read_bytes()
    path.unlink()
    return data


def forge(
    *,
    rows: list[dict] | None = None,
    schema: dict | bytes | None = None,
    schema_encoding: str = "jsonschema",
    document: dict | None = None,
    head: dict | bool | None = None,
    trials: int = 1,
) -> bytes:
    """A well-formed MCAP file (every CRC right) laid out as diffsim's, with parts replaced.

    `rows`: the messages (default: the good samples), each a dict or raw bytes; `schema`: the
    JSON Schema (default: t, position, torque); `document`: overrides of the trial's metadata
    record; `head`: overrides of the recording's (False: no such record).
    """
    if rows is None:
        rows = [
            {"t": t, "position": q, "torque": u}
            for t, q, u in zip(TIME.tolist(), POSITION.tolist(), TORQUE.tolist(), strict=True)
        ]
    if schema is None:
        properties = {"t": "s", "position": "rad", "torque": "N m"}
        schema = {
            "type": "object",
            "properties": {
                k: {"type": "number", "description": f"{k} [{u}]"} for k, u in properties.items()
            },  # fmt: skip
        }
    f = io.BytesIO()
    writer = Writer(f, compression=CompressionType.NONE, enable_data_crcs=True)
    writer.start(profile="diffsim", library="corpus")
    names = []
    for i in range(trials):
        name = "chirp" if i == 0 else f"chirp{i}"
        names.append(name)
        data = schema if isinstance(schema, bytes) else json.dumps(schema).encode()
        sid = writer.register_schema(f"diffsim.trial.{name}", schema_encoding, data)
        cid = writer.register_channel(f"/trials/{name}", "json", sid)
        for k, row in enumerate(rows):
            ns = round(row["t"] * 1e9) if isinstance(row, dict) and "t" in row else k
            raw = row if isinstance(row, bytes) else json.dumps(row).encode()
            writer.add_message(cid, ns, raw, ns, k)
        trial = {
            "name": name,
            "kind": "chirp",
            "joint": "rotary",
            "topic": f"/trials/{name}",
            "samples": str(len(rows)),
            "sample_rate": "100.0",
            "channels": json.dumps(["position", "torque"]),
            "units": json.dumps({"position": "rad", "torque": "N m"}),
            "metadata": json.dumps({"source": "corpus"}),
        }
        trial.update(document or {})
        writer.add_metadata(f"diffsim.trial.{name}", trial)
    recording = {"version": "1", "metadata": "{}", "trials": json.dumps(names)}
    if head is not False:  # False: an MCAP file some other tool wrote
        recording.update(head or {})
        writer.add_metadata("diffsim.recording", recording)
    writer.finish()
    return f.getvalue()


def zstd_bomb() -> bytes:
    """One chunk of 400 MiB of spaces, a few kB compressed (and true to its header)."""
    f = io.BytesIO()
    writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=2**31, enable_data_crcs=True)
    writer.start(profile="diffsim", library="corpus")
    sid = writer.register_schema("diffsim.trial.chirp", "jsonschema", b"{}")
    cid = writer.register_channel("/trials/chirp", "json", sid)
    writer.add_message(cid, 0, b" " * (400 * 2**20), 0, 0)
    writer.finish()
    return f.getvalue()


def good_rows_mcap() -> list[dict]:
    return [
        {"t": t, "position": q, "torque": u}
        for t, q, u in zip(TIME.tolist(), POSITION.tolist(), TORQUE.tolist(), strict=True)
    ]


def with_sample(k: int, **values) -> list:
    rows = good_rows_mcap()
    rows[k] = {**rows[k], **values}
    return rows


def mcap_cases() -> None:
    good = good_recording()
    n = len(good)
    corrupt = "not a readable MCAP file (corrupt or truncated?)"
    case("truncated_half.mcap", good[: n // 2], "mcap", corrupt)
    case("truncated_tail.mcap", good[:-3], "mcap", "corrupt")
    case("truncated_magic.mcap", good[:5], "mcap", corrupt)

    def flip(at: int, bit: int = 0) -> bytes:
        data = bytearray(good)
        data[at] ^= 1 << bit
        return bytes(data)

    case("bitflip_header.mcap", flip(20, 3), "mcap", "corrupt")  # inside the header record
    case("bitflip_chunk.mcap", flip(n // 3, 5), "mcap", "corrupt")  # compressed samples
    case("bitflip_summary.mcap", flip(n - 60, 1), "mcap", "corrupt")  # summary or footer
    case("bitflip_magic.mcap", flip(n - 2, 6), "mcap", "corrupt")
    case("not_mcap.mcap", csv(good_rows()), "mcap", corrupt)
    case("empty.mcap", b"", "mcap", corrupt)
    mcap_content_cases()


def mcap_content_cases() -> None:
    case("wrong_schema_encoding.mcap", forge(schema=b"float64 t\nfloat64 position", schema_encoding="ros2msg"), "mcap", "trial 'chirp'", "jsonschema")  # fmt: skip
    short = {"type": "object", "properties": {"t": {}, "position": {}}}
    case("wrong_schema_properties.mcap", forge(schema=short), "mcap", "trial 'chirp'", "schema has properties ['position', 't']", "expected ['position', 't', 'torque']")  # fmt: skip
    case("schema_not_json.mcap", forge(schema=b"{properties"), "mcap", "trial 'chirp'", "schema is not a JSON Schema object")  # fmt: skip
    case("foreign.mcap", forge(head=False), "mcap", "not a diffsim recording")
    rows = good_rows_mcap()
    for row in rows[5:]:
        del row["torque"]
    case(
        "missing_channel.mcap",
        forge(rows=rows),
        "mcap",
        "trial 'chirp'",
        "sample 5",
        "no 'torque' in the message",
    )
    rows = good_rows_mcap()
    rows[7] = b'{"t": 0.07, "position": '
    case("message_not_json.mcap", forge(rows=rows), "mcap", "trial 'chirp'", "sample 7", "bad message")  # fmt: skip
    case("nan.mcap", forge(rows=with_sample(5, torque=math.nan)), "mcap", "trial 'chirp'", "channel 'torque'", "sample 5", "not finite")  # fmt: skip
    case("inf.mcap", forge(rows=with_sample(9, position=-math.inf)), "mcap", "trial 'chirp'", "channel 'position'", "sample 9", "not finite")  # fmt: skip
    case("string_value.mcap", forge(rows=with_sample(3, position="0.5")), "mcap", "trial 'chirp'", "sample 3", "not a number")  # fmt: skip
    case("duplicate_time.mcap", forge(rows=with_sample(10, t=TIME[9])), "mcap", "trial 'chirp'", "sample 10", "does not strictly increase")  # fmt: skip
    case("decreasing_time.mcap", forge(rows=with_sample(20, t=0.05)), "mcap", "trial 'chirp'", "sample 20", "does not strictly increase")  # fmt: skip
    case("zero_samples.mcap", forge(rows=[]), "mcap", "trial 'chirp'", "0 sample(s); a trial needs 2")  # fmt: skip
    case("one_sample.mcap", forge(rows=good_rows_mcap()[:1]), "mcap", "trial 'chirp'", "1 sample(s); a trial needs 2")  # fmt: skip
    case("no_trials.mcap", forge(trials=0), "mcap", "no trials")
    case("samples_mismatch.mcap", forge(document={"samples": "41"}), "mcap", "trial 'chirp'", "40 messages, metadata says 41")  # fmt: skip
    case("bad_trial_metadata.mcap", forge(document={"channels": '["position", '}), "mcap", "trial 'chirp'", "malformed metadata")  # fmt: skip
    case("missing_unit.mcap", forge(document={"units": json.dumps({"position": "rad"})}), "mcap", "trial 'chirp'", "channel 'torque'", "no unit")  # fmt: skip
    case("unknown_kind.mcap", forge(document={"kind": "dance"}), "mcap", "trial 'chirp'", "kind 'dance'")  # fmt: skip
    case("unknown_joint.mcap", forge(document={"joint": "helical"}), "mcap", "trial 'chirp'", "joint 'helical'")  # fmt: skip
    case("future_version.mcap", forge(head={"version": "99"}), "mcap", "format version 99")
    case("missing_trial.mcap", forge(head={"trials": json.dumps(["chirp", "walk"])}), "mcap", "trial 'walk'", "no diffsim.trial.walk metadata")  # fmt: skip
    case("duplicate_trial.mcap", forge(head={"trials": json.dumps(["chirp", "chirp"])}), "mcap", "trial 'chirp'", "more than once")  # fmt: skip
    # Issue 20: wrongly typed or hostile metadata, shared topics, absurd times, a bomb.
    case("channels_not_list.mcap", forge(document={"channels": "5"}), "mcap", "trial 'chirp'", "'channels' is 5, not a list of names")  # fmt: skip
    case("unit_not_string.mcap", forge(document={"units": json.dumps({"position": 5, "torque": "N m"})}), "mcap", "trial 'chirp'", "'units' is")  # fmt: skip
    case("deep_metadata.mcap", forge(document={"metadata": "[" * 3000 + "]" * 3000}), "mcap", "trial 'chirp'", "nested too deeply")  # fmt: skip
    rows = good_rows_mcap()
    rows[3] = json.dumps(rows[3]).replace(repr(rows[3]["position"]), "9" * 400).encode()
    case("huge_integer.mcap", forge(rows=rows), "mcap", "trial 'chirp'", "sample 3", "out of range")  # fmt: skip
    case("shared_topic.mcap", forge(trials=2, document={"topic": "/trials/chirp"}), "mcap", "name the same topic '/trials/chirp'")  # fmt: skip
    rows = [
        json.dumps({"t": k * 1e300, "position": 0.1, "torque": 0.0}).encode() for k in range(40)
    ]
    case("time_1e300.mcap", forge(rows=rows), "mcap", "trial 'chirp'", "sample rate of 1e-300 Hz")  # fmt: skip
    case("zstd_bomb.mcap", zstd_bomb(), "mcap", "a compression bomb?")


# -- model, gains and posterior files -----------------------------------------------------------


def model(**changes) -> dict:
    document = {
        "version": 1,
        "joint": "rotary",
        "friction": "viscous",
        "parameters": {"inertia": {"value": 0.01, "unit": "kg m^2"}, "damping": {"value": 0.1}},
        "controller": {"type": "pd", "sample_rate": 1000.0, "kp": 5.0, "kd": 0.05},
    }
    for key, value in changes.items():
        if value is None:
            document.pop(key)
        else:
            document[key] = value
    return document


def param(**values) -> dict:
    p = model()["parameters"]
    for name, value in values.items():
        if value is None:
            p.pop(name)
        else:
            p[name] = value if isinstance(value, dict | list | str) else {"value": value}
    return p


def controller(**gains) -> dict:
    c = model()["controller"]
    for name, value in gains.items():
        if value is None:
            c.pop(name)
        else:
            c[name] = value
    return c


def js(document) -> str:
    return json.dumps(document, indent=1)  # NaN and Infinity as Python's json writes them


# The chain's account the report prints (required with any mcmc object): a complete one, so a
# case's error is about the field it breaks.
CHAIN = {
    "walkers": 16, "steps": 200, "burn_in": 20, "thin": 2, "samples": 1440,
    "acceptance_fraction": 0.3, "steps_per_autocorrelation_time": 10.0,
    "likelihood": {"noise": "gaussian"},
}  # fmt: skip


def model_cases() -> None:
    m = "model"
    case("negative_inertia.json", js(model(parameters=param(inertia=-0.01))), m, "parameter 'inertia'", "-0.01 must be > 0")  # fmt: skip
    case("zero_inertia.json", js(model(parameters=param(inertia=0.0))), m, "parameter 'inertia'", "must be > 0")  # fmt: skip
    case("negative_damping.json", js(model(parameters=param(damping=-0.1))), m, "parameter 'damping'", "must be >= 0")  # fmt: skip
    case("nan_damping.json", js(model(parameters=param(damping=math.nan))), m, "parameter 'damping'", "nan is not finite")  # fmt: skip
    case("inf_inertia.json", js(model(parameters=param(inertia=math.inf))), m, "parameter 'inertia'", "inf is not finite")  # fmt: skip
    case("huge_inertia.json", js(model(parameters=param(inertia=1.0))).replace('"value": 1.0', '"value": 1e400'), m, "parameter 'inertia'", "inf is not finite")  # fmt: skip
    case("string_value.json", js(model(parameters=param(inertia={"value": "0.01"}))), m, "parameter 'inertia'", "'0.01' is not a number")  # fmt: skip
    case("bool_value.json", js(model(parameters=param(damping={"value": True}))), m, "parameter 'damping'", "True is not a number")  # fmt: skip
    case("bare_value.json", js(model(parameters=param(inertia=[0.01]))), m, "parameter 'inertia' must be an object with a 'value'")  # fmt: skip
    case("no_parameters.json", js(model(parameters=None)), m, "'parameters' must be an object")
    case("parameters_list.json", js(model(parameters=[0.01, 0.1])), m, "'parameters' must be an object")  # fmt: skip
    case("no_inertia.json", js(model(parameters=param(inertia=None))), m, "holding at least 'inertia'")  # fmt: skip
    case("unknown_parameter.json", js(model(parameters=param(intertia=0.01))), m, "unknown parameter 'intertia'")  # fmt: skip
    case("wrong_version.json", js(model(version="1")), m, "version must be 1, got '1'")
    case("unknown_friction.json", js(model(friction="sticky")), m, "friction 'sticky'")
    case("friction_not_string.json", js(model(friction=["viscous"])), m, "friction ['viscous']")
    case("unknown_joint.json", js(model(joint="helical")), m, "joint 'helical'")
    case("stops_reversed.json", js(model(parameters=param(lower_limit=1.0, upper_limit=-1.0))), m, "lower_limit", "upper_limit")  # fmt: skip
    case("delay_fraction.json", js(model(parameters=param(delay=2.5))), m, "parameter 'delay'", "whole number")  # fmt: skip
    case("delay_huge.json", js(model(parameters=param(delay=1e30))), m, "parameter 'delay'")
    case("controller_list.json", js(model(controller=["pd", 5.0])), m, "'controller' must be an object")  # fmt: skip
    case("controller_unknown.json", js(model(controller=controller(type="mpc"))), m, "controller type 'mpc'")  # fmt: skip
    case("controller_gain_string.json", js(model(controller=controller(kp="5"))), m, "controller gain 'kp'", "not a number")  # fmt: skip
    case("controller_gain_inf.json", js(model(controller=controller(kd=math.inf))), m, "controller gain 'kd'", "not finite")  # fmt: skip
    case("controller_missing_gain.json", js(model(controller=controller(kd=None))), m, "controller 'pd'", "'kd'")  # fmt: skip
    case("controller_unknown_gain.json", js(model(controller=controller(ki=1.0))), m, "controller 'pd'", "'ki'")  # fmt: skip
    case("velocity_cutoff_string.json", js(model(controller=controller(velocity_cutoff="fast"))), m, "velocity_cutoff", "not a number")  # fmt: skip
    inner = {"type": "admittance", "stiffness": 10.0, "damping": 1.0, "inner": 5}
    case("inner_not_object.json", js(model(controller=inner)), m, "'inner'", "must be an object")  # fmt: skip
    case("sample_rate_zero.json", js(model(controller=controller(sample_rate=0))), m, "sample_rate", "must be > 0")  # fmt: skip
    case("sample_rate_huge.json", js(model(controller=controller(sample_rate=1e12))), m, "sample_rate", "1e+12")  # fmt: skip
    case("sample_rate_string.json", js(model(controller=controller(sample_rate="1 kHz"))), m, "sample_rate", "not a number")  # fmt: skip
    case("sensor_list.json", js(model(sensor=[0.001])), m, "'sensor' must be an object")
    case("sensor_negative.json", js(model(sensor={"resolution": -0.001})), m, "resolution", "must be >= 0")  # fmt: skip
    # Not a model at all (report reads these too).
    case("not_json.json", "inertia = 0.01\ndamping = 0.1\n", "model", "not valid JSON", report=True)  # fmt: skip
    case("empty.json", "", "model", "not valid JSON", report=True)
    case("array.json", "[1, 2]", "model", "must hold a JSON object", report=True)
    case("latin1.json", js(model()).replace("kg m^2", "kg m\u00b2").encode("latin-1"), "model", "not valid JSON", report=True)  # fmt: skip
    case("truncated.json", js(model())[:70], "model", "not valid JSON", report=True)
    case("deep.json", js(model(parameters="@")).replace('"@"', "[" * 3000 + "]" * 3000), "model", "nested too deeply", report=True)  # fmt: skip
    case("integer_400_digits.json", js(model(parameters=param(inertia=123456789))).replace("123456789", "9" * 400), m, "parameter 'inertia'", "inf is not finite")  # fmt: skip
    # Valid for every reader of the model, not for the report's (the fit's account).
    r = "report"
    case("mcmc_null.json", js(model() | {"mcmc": None}), r, "mcmc: expected an object, found None")  # fmt: skip
    case("samples_file_in_dir.json", js(model(mcmc=CHAIN | {"samples_file": "sub/x.npz"})), r, "mcmc.samples_file", "a file name beside this file")  # fmt: skip
    case("trial_name_number.json", js(model(trials=[{"name": 5}])), r, "trials[0].name: expected a string, found 5")  # fmt: skip
    case("trace_lengths.json", js(model(trials=[{"name": "a", "trace": {"time": [0, 1], "measured": [0], "predicted": [0, 1]}}])), r, "trials[0].trace", "lists of one length")  # fmt: skip
    case("std_string.json", js(model(parameters=param(damping={"value": 0.1, "std": "small"}))), r, "parameters.damping.std: expected a number")  # fmt: skip


def gains_cases() -> None:
    # `diffsim report MODEL.json --gains GAINS.json` reads these.
    case("gains_not_json.json", "kp: 5\n", "gains", "not valid JSON")
    case("gains_list.json", "[5.0, 0.05]", "gains", "must hold a JSON object")
    case("gains_section_list.json", js({"version": 1, "gains": [5.0, 0.05]}), "gains", "'gains'", "must be an object")  # fmt: skip
    case("gains_missing_value.json", js({"version": 1, "sample_rate": 1000.0, "gains": {"kp": {"unit": "N m/rad"}}}), "gains", "gain 'kp'", "'value'")  # fmt: skip
    case("gains_nan.json", js({"version": 1, "sample_rate": 1000.0, "gains": {"kp": {"value": math.nan}}}), "gains", "gain 'kp'", "not finite")  # fmt: skip
    case("gains_rate_string.json", js({"version": 1, "sample_rate": "1 kHz", "gains": {"kp": {"value": 5.0}}}), "gains", "sample_rate: expected a number, found '1 kHz'")  # fmt: skip
    case("gains_deep.json", '{"version": 1, "gains": ' + "[" * 3000 + "]" * 3000 + "}", "gains", "nested too deeply")  # fmt: skip


def npz(**arrays) -> bytes:
    f = io.BytesIO()
    np.savez(f, **arrays)
    return f.getvalue()


def posterior_cases() -> None:
    # `diffsim tune MODEL.json --posterior SAMPLES.npz` reads these.
    rng = np.random.default_rng(0)
    inertia = 0.01 * (1 + 0.05 * rng.standard_normal(50))
    damping = 0.1 * (1 + 0.05 * rng.standard_normal(50))
    bad = damping.copy()
    bad[17] = np.nan
    case("posterior_nan.npz", npz(inertia=inertia, damping=bad), "posterior", "'damping'", "sample 17")  # fmt: skip
    neg = inertia.copy()
    neg[3] = -0.01
    case("posterior_negative.npz", npz(inertia=neg, damping=damping), "posterior", "'inertia'", "sample 3")  # fmt: skip
    case("posterior_no_parameters.npz", npz(x=inertia), "posterior", "neither 'samples' + 'names' nor arrays named after parameters")  # fmt: skip
    case("posterior_shape.npz", npz(samples=np.ones((5, 3)), names=np.array(["inertia", "damping"])), "posterior", "'samples' must be [n, p]")  # fmt: skip
    case("posterior_not_npz.npz", b"inertia,damping\n0.01,0.1\n", "posterior", "not a readable .npz file")  # fmt: skip
    pickled = npz(samples=np.array([{"inertia": 0.01}] * 3, dtype=object), names=np.array(["inertia"]))  # fmt: skip
    case("posterior_pickle.npz", pickled, "posterior", "holds Python objects (a pickle), which are never loaded")  # fmt: skip
    case("posterior_extra_column.npz", npz(inertia=inertia, damping=damping, gravity=np.full(50, 1e300)), "posterior", "'gravity' is not a parameter of the model")  # fmt: skip
    dup = npz(samples=np.c_[inertia, damping, damping], names=np.array(["inertia", "damping", "damping"]))  # fmt: skip
    case("posterior_duplicate_names.npz", dup, "posterior", "'damping' names more than one column")  # fmt: skip


def main() -> None:
    for old in HERE.iterdir():
        if old.suffix in (".csv", ".mat", ".mcap", ".json", ".npz"):
            old.unlink()
    log_cases()
    log_cases_issue_20()
    mat_cases()
    mcap_cases()
    model_cases()
    gains_cases()
    posterior_cases()
    (HERE / "cases.json").write_text(json.dumps(CASES, indent=1) + "\n")
    sizes = {c["file"]: (HERE / c["file"]).stat().st_size for c in CASES}
    largest = max(sizes, key=sizes.get)
    print(f"{len(CASES)} files, largest {largest} ({sizes[largest]} bytes)")


if __name__ == "__main__":
    main()
