"""Every number in MODEL.json is finite, or `identify` exits 2 naming the field (issue 20).

`jsonable` used to turn any NaN into null, so a metric gone wrong (`identify` on t = 1e300 s
wrote 8 null metrics, exit 0) reached the file as a silent null that `write_json`'s check
never saw. Now a null is written only where the document says why a number is undefined (a
diverged run beside its `diverged_at`, a Ljung-Box test of too short residuals)."""

from __future__ import annotations

import dataclasses
import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout

import pytest

import diffsim
import identify._metrics
from diffsim._cli import main
from diffsim._files import jsonable
from identify._document import _undefined_as_null
from tests.conftest import write_viscous_chirp


def _cli(*argv) -> tuple[int, str]:
    err = io.StringIO()
    with redirect_stdout(io.StringIO()), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, err.getvalue()


def test_jsonable_keeps_a_nan_when_strict_and_write_json_refuses_it(tmp_path):
    document = jsonable({"trials": [{"metrics": {"rmse": math.nan}}]}, strict=True)
    with pytest.raises(diffsim.InputError, match=r"trials\[0\]\.metrics\.rmse is nan"):
        diffsim._files.write_json(tmp_path / "m.json", document)
    assert not (tmp_path / "m.json").exists()
    assert jsonable({"x": math.inf}) == {"x": None}  # the default, for the other documents


def test_only_the_numbers_the_document_explains_become_null():
    document = {
        "adequacy": {"runs": [{"rmse": math.nan, "fit_percent": math.nan, "diverged_at": 0.5}]},
        "trials": [{"metrics": {"ljung_box": {"statistic": math.nan, "p_value": math.nan}}}],
        "validation": {"rmse": math.nan},
    }
    out = jsonable(_undefined_as_null(document), strict=True)
    assert out["adequacy"]["runs"][0] == {"rmse": None, "fit_percent": None, "diverged_at": 0.5}
    assert out["trials"][0]["metrics"]["ljung_box"] == {"statistic": None, "p_value": None}
    assert math.isnan(out["validation"]["rmse"])  # unexplained: kept, for write_json to refuse


@pytest.mark.slow  # two fits: 80 s on the shared machine under load
def test_identify_exits_2_naming_a_metric_gone_wrong(tmp_path, monkeypatch):
    recording = write_viscous_chirp(tmp_path / "c.mcap", duration=0.5, rate=200.0, f0=0.5)
    monkeypatch.setattr(identify._metrics, "rmse", lambda measured, predicted: math.nan)
    out = tmp_path / "m.json"
    code, err = _cli("identify", tmp_path / "c.mcap", "--friction", "viscous", "-o", out)
    assert code == 2 and err.count("\n") == 1, err
    assert "m.json" in err and ".rmse is nan, not a finite number" in err, err
    assert not out.exists()
    monkeypatch.undo()
    # The same fit with honest metrics is written, no null in it; the trial named with rich
    # markup ("[/]" crashed identify's last line after MODEL.json was written).
    trial = dataclasses.replace(recording.trials[0], name="chirp [/] \x1b[31m")
    diffsim.write_recording(tmp_path / "c.mcap", diffsim.Recording((trial,)), force=True)
    code, err = _cli("identify", tmp_path / "c.mcap", "--friction", "viscous", "-o", out)
    assert code == 0, err
    assert "null" not in out.read_text()
    assert json.loads(out.read_text())["trials"]


def _tuned(performance: dict, margin: float):
    """A feasible PD tuning result as `tune.tune` returns it, with the figures given."""
    from tune._optimise import TunedGains

    constraint = {"margin": margin, "unit": "dB", "required": 6.0, "ok": True}
    return TunedGains(
        structure="pd",
        task="track",
        objective_name="tracking",
        sample_period=1e-3,
        kind="rotary",
        status="feasible",
        binding=None,
        gains={"kp": 20.0, "kd": 0.1},
        baseline={"kp": 30.0, "kd": 0.1},
        performance=performance,
        baseline_performance={"objective": 2.0, "rmse": 0.02},
        constraints={"gain_margin_kh_100": constraint},
        baseline_constraints={"gain_margin_kh_100": dict(constraint, margin=1.0)},
        robust=None,
        optimiser={
            "converged": True,
            "iterations": 3,
            "stop": "tolerance",
            "multipliers": {},
            "residual": 1e-9,
            "tol": 1e-6,
            "complementarity": 0.0,
            "max_violation": -1.0,
        },
        warnings=(),
        traces={},
    )


def _tune_cli(tmp_path, monkeypatch, result) -> tuple[int, str, object]:
    import tune

    model = tmp_path / "MODEL.json"
    joint = diffsim.Joint(inertia=0.07, damping=0.4)
    document = diffsim.model_document(
        joint, controller=diffsim.controllers.PD(30.0, 0.1), sample_rate=1000.0
    )
    model.write_text(json.dumps(document))
    monkeypatch.setattr(tune, "tune", lambda *a, **k: result)  # the tuning's figures, given
    out = tmp_path / "GAINS.json"
    code, err = _cli("tune", model, "--rate", 1000, "--task", "track", "--duration", 0.1, "-o", out)
    return code, err, out


def test_tune_exits_2_naming_a_metric_gone_wrong(tmp_path, monkeypatch):
    # GAINS.json was built with the lenient jsonable: a NaN metric reached the file as null,
    # exit 0. Now: exit 2 naming the field, and no file.
    result = _tuned({"objective": 1.0, "rmse": math.nan}, margin=3.0)
    code, err, out = _tune_cli(tmp_path, monkeypatch, result)
    assert code == 2, err
    assert "performance.rmse is nan" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_an_infinite_margin_is_null_where_the_document_says_so(tmp_path, monkeypatch):
    # A loop without a phase crossover has an infinite gain margin: an answer, not an error.
    result = _tuned({"objective": 1.0, "rmse": 0.01}, margin=math.inf)
    code, err, out = _tune_cli(tmp_path, monkeypatch, result)
    assert code == 0, err
    constraint = json.loads(out.read_text())["constraints"]["gain_margin_kh_100"]
    assert constraint["margin"] is None and constraint["margin_infinite"] == "+inf"
    assert diffsim.documents.gains.read_gains(out)["gains"]["kp"]["value"] == 20.0
