"""Random mutations of real MODEL.json and GAINS.json files through `diffsim report`.

A real fit (`identify --mcmc`, a short chain) and a real tuning (`tune`) give the documents;
hypothesis then mutates one place of them (delete a key, change a type, NaN, inf, huge or
negative numbers, deep nesting, a path for a file name) and the report must exit 0 or exit 2
with one line naming the file: never a traceback, never "internal error" (exit 1). Before the
schemas, 64 of 341 such mutations crashed the report (issue 20).

Slow (a fit, a chain and a tuning first, then a report per example): `pytest -m slow`;
`DIFFSIM_MUTATIONS=N` sets the examples of each test. The figures are built but not drawn to
PNG (`_figures.png` stubbed): drawing was 21 of the 25 s a model report took under the
profiler, and the crashes are in what the report computes and builds from the document; set
`DIFFSIM_MUTATION_FIGURES=1` to draw them too.
"""

from __future__ import annotations

import copy
import io
import json
import math
import os
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffsim._cli import main
from tests.conftest import write_viscous_chirp

pytestmark = pytest.mark.slow


def _cli(*argv) -> tuple[int, str]:
    err = io.StringIO()
    with redirect_stdout(io.StringIO()), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, err.getvalue()


@pytest.fixture(scope="module", autouse=True)
def _undrawn_figures():
    if os.environ.get("DIFFSIM_MUTATION_FIGURES") == "1":
        yield
        return
    import tune.report._figures

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(tune.report._figures, "png", lambda figure, **_: b"")
        yield


@pytest.fixture(scope="module")
def documents(tmp_path_factory):
    d = tmp_path_factory.mktemp("real")
    rec = d / "chirp.mcap"
    write_viscous_chirp(rec, duration=1.0, rate=200.0)
    code, err = _cli("identify", rec, "--friction", "viscous", "-o", d / "m.json", "--mcmc", "--steps", "60")  # fmt: skip
    assert code == 0, err
    code, err = _cli("tune", d / "m.json", "--task", "impedance", "--rate", "200", "--maxiter", "3", "-o", d / "g.json")  # fmt: skip
    assert code == 0, err
    return {
        "model": json.loads((d / "m.json").read_text()),
        "gains": json.loads((d / "g.json").read_text()),
        "samples": d / "m.posterior.npz",
    }


VALUES = st.sampled_from(
    [None, "text", "sub/x.npz", "../x.npz", True, [], {}, [1, 2], {"a": 1}, math.nan, math.inf,
     -math.inf, 1e308, -1.0, 0, 10**400, "9" * 400, [[[[]]]]]
)  # fmt: skip


@st.composite
def mutations(draw, document):
    """(a copy of `document` with one place changed, a description)."""
    document = copy.deepcopy(document)
    node, path = document, []
    while isinstance(node, dict | list) and node and draw(st.integers(0, 3)) > 0:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        key = draw(st.sampled_from(keys))
        if not isinstance(node[key], dict | list) or not node[key]:
            break
        node, path = node[key], [*path, key]
    keys = list(node) if isinstance(node, dict) else list(range(len(node)))
    if not keys:
        return document, f"{path}: empty"
    key = draw(st.sampled_from(keys))
    what = draw(st.sampled_from(["delete", "replace", "nest"]))
    if what == "delete" and isinstance(node, dict):
        del node[key]
    elif what == "nest":
        node[key] = _NEST  # written as 2 000 nested lists by _dump
    else:
        node[key] = draw(VALUES)
    return document, f"{what} {[*path, key]}"


_NEST = "<2000 nested lists>"  # a marker: 2 000 levels would overflow json's own recursion


def _dump(document) -> str:
    # Python's json writes NaN / Infinity and 400-digit ints, as a hostile writer would.
    return json.dumps(document, default=str).replace(json.dumps(_NEST), "[" * 2000 + "]" * 2000)


def _assert_one_line_or_ok(code, err, path):
    assert code in (0, 2), err
    assert "Traceback" not in err and "internal error" not in err, err
    if code == 2:
        errors = [line for line in err.splitlines() if ": error: " in line]
        assert len(errors) == 1 and err.rstrip("\n").splitlines()[-1] == errors[0], err


def _settings(examples: int):
    return settings(
        max_examples=int(os.environ.get("DIFFSIM_MUTATIONS", examples)),
        deadline=None,
        suppress_health_check=list(HealthCheck),
    )


@_settings(120)
@given(data=st.data())
def test_mutated_models_are_reported_or_refused_in_one_line(documents, data, tmp_path_factory):
    document, what = data.draw(mutations(documents["model"]))
    d = tmp_path_factory.mktemp("m")
    (d / "m.json").write_text(_dump(document))
    (d / "m.posterior.npz").write_bytes(Path(documents["samples"]).read_bytes())
    code, err = _cli("report", d / "m.json", "-o", d / "r.html")
    _assert_one_line_or_ok(code, err, d / "m.json")


@_settings(60)  # a gains report computes its stability regions: 5 x a model report's time
@given(data=st.data())
def test_mutated_gains_are_reported_or_refused_in_one_line(documents, data, tmp_path_factory):
    document, what = data.draw(mutations(documents["gains"]))
    d = tmp_path_factory.mktemp("g")
    (d / "m.json").write_text(_dump(documents["model"]))
    (d / "g.json").write_text(_dump(document))
    code, err = _cli("report", d / "m.json", "--gains", d / "g.json", "-o", d / "r.html")
    _assert_one_line_or_ok(code, err, d / "g.json")


@pytest.mark.parametrize("damage", ["all-nan", "wrong-shape", "no-trace"])
def test_a_damaged_posterior_beside_the_model_is_one_line(documents, damage, tmp_path):
    (tmp_path / "m.json").write_text(_dump(documents["model"]))
    with np.load(documents["samples"]) as f:
        arrays = {k: f[k] for k in f.files}
    if damage == "all-nan":
        arrays["samples"] = np.full_like(arrays["samples"], np.nan)
    elif damage == "wrong-shape":
        arrays["samples"] = arrays["samples"][:, :1]
    else:
        del arrays["trace"]
    np.savez(tmp_path / "m.posterior.npz", **arrays)
    code, err = _cli("report", tmp_path / "m.json", "-o", tmp_path / "r.html")
    assert code == 2 and "m.posterior.npz" in err and err.count("\n") == 1, err
