"""`diffsim report`: one self-contained page with every figure, table and warning, from MODEL.json
and its samples; end to end from an identified and sampled model."""

import base64
import json
import re

import numpy as np
import pytest

from diffsim._cli import main
from tests.conftest import VISCOUS_CHIRP_TRUTH, write_viscous_chirp
from tune.report import Image, Paragraph, Section, Table, Warnings, render

PNG = b"\x89PNG\r\n\x1a\n"


def _trace(n=300, period=0.01, phase=0.0):
    t = np.arange(n) * period
    measured = np.sin(3 * t + phase) * np.exp(-0.3 * t)
    return {
        "time": t.tolist(),
        "measured": measured.tolist(),
        "predicted": (measured + 0.01 * np.cos(40 * t)).tolist(),
        "stride": 1,
    }


def _band(trace):
    q = np.asarray(trace["predicted"])
    return {
        "time": trace["time"],
        "q05": (q - 0.02).tolist(),
        "q50": q.tolist(),
        "q95": (q + 0.02).tolist(),
        "predictive_q05": (q - 0.05).tolist(),
        "predictive_q95": (q + 0.05).tolist(),
        "draws": 50,
        "stride": 1,
    }


def _response():
    f = np.geomspace(0.1, 50, 120)
    h = 1 / (0.05 * 2j * np.pi * f + 0.2)
    return {
        "frequency": f.tolist(),
        "magnitude_db": (20 * np.log10(abs(h))).tolist(),
        "phase_deg": np.degrees(np.angle(h)).tolist(),
        "coherence": np.full(f.size, 0.98).tolist(),
    }


NAMES = ["inertia", "damping", "coulomb", "noise_std.chirp"]


def model_document() -> dict:
    chirp, swing, held = _trace(), _trace(phase=0.5), _trace(phase=1.0)
    metrics = {
        "fit_percent": 97.1,
        "rmse": 0.002,
        "relative_error_percent": 2.1,
        "ljung_box": {"statistic": 30.0, "p_value": 0.04},
    }
    posterior = {"mean": 0.05, "std": 0.001, "q05": 0.0484, "q50": 0.05, "q95": 0.0516}
    return {
        "version": 1,
        "joint": "rotary",
        "friction": "coulomb",
        "parameters": {
            "inertia": {
                "value": 0.05,
                "unit": "kg m^2",
                "std": 0.001,
                "ci95": [0.048, 0.052],
                "posterior": posterior,
            },
            "damping": {
                "value": 0.2,
                "unit": "N m s/rad",
                "std": 0.004,
                "ci95": [0.19, 0.21],
                "posterior": {**posterior, "mean": 0.2},
            },
            "coulomb": {
                "value": 0.1,
                "unit": "N m",
                "std": 0.002,
                "ci95": [0.096, 0.104],
                "posterior": {**posterior, "mean": 0.1},
            },
            "static": {"value": 0.0, "unit": "N m", "std": 0.0, "ci95": [0, 0], "fixed": True},
        },
        "free": ["inertia", "damping", "coulomb"],
        "correlation": [[1, 0.1, 0.1], [0.1, 1, -0.97], [0.1, -0.97, 1]],
        "trials": [
            {"name": "chirp", "kind": "chirp", "samples": 300, "metrics": metrics, "trace": chirp},
            {
                "name": "swing",
                "kind": "free_swing",
                "samples": 300,
                "metrics": metrics,
                "trace": swing,
            },
        ],
        "validation": [
            {
                "name": "held <b>out</b>",
                "kind": "chirp",
                "samples": 300,
                "metrics": metrics,
                "trace": held,
            }
        ],
        "frequency_response": {
            "chirp": {
                "inertia": 0.05,
                "damping": 0.2,
                "dc_gain_db": 14.0,
                "corner_frequency": 4.0,
                "band_hz": [0.1, 20.0],
                "measured": _response(),
            }
        },
        "criteria": {
            "viscous": {"aic": -100.0, "bic": -90.0, "parameters": 5, "residuals": 600},
            "coulomb": {"aic": -130.0, "bic": -115.0, "parameters": 6, "residuals": 600},
        },
        "warnings": ["damping and coulomb cannot be told apart <script>alert(1)</script>"],
        "notes": ["a note"],
        "optimiser": {"method": "levenberg_marquardt", "iterations": 7},
        "mcmc": {
            "walkers": 8,
            "steps": 500,
            "burn_in": 40,
            "thin": 5,
            "samples": 736,
            "acceptance_fraction": 0.31,
            "steps_per_autocorrelation_time": 25.0,
            "likelihood": {"noise": "gaussian"},
            "autocorrelation_time": dict.fromkeys(NAMES, 20.0),
            "effective_sample_size": dict.fromkeys(NAMES, 184.0),
            "priors": {n: {"distribution": "log-uniform", "low": 1e-3, "high": 1.0} for n in NAMES},
            "warnings": ["the chain (500 steps) is shorter than 50 autocorrelation times"],
            "samples_file": "model.posterior.npz",
            "predictive": {"chirp": _band(chirp), "swing": _band(swing)},
        },
    }


def write_model(directory) -> tuple:
    """A small MODEL.json and its samples `.npz`; the number of figures the report must show."""
    rng = np.random.default_rng(0)
    path = directory / "model.json"
    path.write_text(json.dumps(model_document()))
    samples = np.array([0.05, 0.2, 0.1, 1e-3]) * (1 + 0.02 * rng.standard_normal((400, 4)))
    np.savez_compressed(
        directory / "model.posterior.npz",
        samples=samples,
        names=np.array(NAMES),
        trace=samples[:400].reshape(50, 8, 4),
        trace_steps=np.arange(0, 500, 10),
    )
    # 3 overlays (2 trials, 1 validation), 1 Bode, corner, trace plot, 2 predictive bands
    return path, 8


def _images(html: str) -> list[bytes]:
    sources = re.findall(r'<img src="([^"]+)"', html)
    assert all(s.startswith("data:image/png;base64,") for s in sources)
    return [base64.b64decode(s.split(",", 1)[1]) for s in sources]


def test_report_holds_every_figure_table_and_warning(tmp_path):
    path, figures = write_model(tmp_path)
    out = tmp_path / "report.html"
    assert main(["report", str(path), "-o", str(out)]) == 0
    html = out.read_text()
    images = _images(html)
    assert len(images) == figures
    assert all(im.startswith(PNG) and len(im) > 5000 for im in images)
    # Self-contained: nothing is fetched from anywhere.
    assert not re.search(r'(src|href)="(https?:)?//', html)
    for section in (
        "Summary",
        "Warnings",
        "Fit overlays",
        "Frequency response",
        "Posterior",
        "Model selection",
        "Numbers",
    ):
        assert f"<h2>{section}</h2>" in html
    # Summary: value, unit, std, intervals, identifiable or not.
    row = re.search(r"<tr><td>damping</td>(.*?)</tr>", html).group(1)
    assert "0.2" in row and "N m s/rad" in row and "[0.19, 0.21]" in row
    assert "no (correlation -0.97 with coulomb)" in row
    assert re.search(r"<tr><td>inertia</td>.*?<td>yes</td></tr>", html)
    assert re.search(r"<tr><td>static</td>.*?<td>fixed</td></tr>", html)
    # Every warning, escaped; the MCMC's too.
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html and "<script>alert" not in html
    assert "MCMC: the chain (500 steps) is shorter" in html and "note: a note" in html
    assert "held &lt;b&gt;out&lt;/b&gt;" in html
    # Model selection: least BIC first, chosen marked, delta BIC.
    selection = html[html.index("<h2>Model selection</h2>") :]
    assert selection.index("<td>coulomb</td>") < selection.index("<td>viscous</td>")
    assert "<td>25.0</td>" in selection


def test_report_without_posterior_or_traces(tmp_path):
    document = model_document()
    del document["mcmc"]
    for t in document["trials"]:
        del t["trace"]
    path = tmp_path / "plain.json"
    path.write_text(json.dumps(document))
    out = tmp_path / "plain.html"
    assert main(["report", str(path), "-o", str(out)]) == 0
    html = out.read_text()
    assert len(_images(html)) == 2  # the validation overlay and the Bode plot
    assert "no trace stored" in html and "<h2>Posterior</h2>" not in html


def test_gains_section(tmp_path):
    path, figures = write_model(tmp_path)
    gains = {
        "version": 1,
        "sample_rate": 1000.0,
        "gains": {
            "kp": {"value": 20.0, "unit": "N m/rad"},
            "kd": {"value": 0.05, "unit": "N m s/rad"},
        },
        "baseline": {"kp": {"value": 10.0}, "kd": {"value": 0.02}},
        "baseline_source": "default",
        "constraints": {
            "passivity": {"margin": 0.0584, "unit": "N m s/rad", "ok": True},
            "stability_kh_100": {
                "margin": -0.001,
                "unit": "1 - |z|max",
                "ok": False,
                "gain_margin_db": 3.23,
                "phase_margin_deg": 1.24,
            },
        },  # fmt: skip
        "performance": {"cost": 0.0035, "objective": 0.0035, "rmse": 0.0035, "peak_torque": 4.97},
        "baseline_performance": {"cost": 0.0051, "objective": 0.0051, "rmse": 0.0051},
    }
    (tmp_path / "gains.json").write_text(json.dumps(gains))
    out = tmp_path / "r.html"
    assert main(["report", str(path), "--gains", str(tmp_path / "gains.json"), "-o", str(out)]) == 0
    html = out.read_text()
    assert len(_images(html)) == figures + 1 and "<h2>Gains</h2>" in html
    assert re.search(r"<tr><td>kp</td><td>20</td><td>10</td><td>N m/rad</td></tr>", html)
    assert "half the passive limit 2b/T" in html  # what the baseline is
    assert "{&#39;" not in html and "{'" not in html  # tables, not Python dicts
    row = r"<tr><td>stability kh 100</td><td>-0.001</td><td>1 - \|z\|max</td><td>NO</td>"
    assert re.search(row + r"<td>gain margin 3.23 dB, phase margin 1.24 deg</td></tr>", html)
    # rmse, cost and objective are one number here (no penalty): one row, with its unit
    assert re.search(r"<tr><td>rmse</td><td>0.0035</td><td>0.0051</td><td>rad</td></tr>", html)
    assert "<td>cost</td>" not in html and "<td>objective</td>" not in html
    assert re.search(r"<tr><td>peak torque</td><td>4.97</td><td>-</td><td>N m</td></tr>", html)
    assert 'rendered " +' not in html and 'render-check" data-images="' in html
    assert re.search(r"<div id=\"render-check\"[^>]* hidden>", html)  # no text for a reader


def test_refusals_write_nothing(tmp_path, capsys):
    path, _ = write_model(tmp_path)
    out = tmp_path / "r.html"
    out.write_text("old")
    assert main(["report", str(path), "-o", str(out)]) == 2
    assert out.read_text() == "old" and "--force" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["report", str(bad), "-o", str(tmp_path / "x.html")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    bad.write_text(json.dumps({"version": 1, "parameters": {}}))
    assert main(["report", str(bad), "-o", str(tmp_path / "x.html")]) == 2
    assert not (tmp_path / "x.html").exists()


def test_render_escapes_and_orders_blocks():
    html = render(
        "T <1>",
        [
            Section(
                "A & B",
                [
                    Paragraph("p <i>"),
                    Table(["h"], [["<c>"]]),
                    Warnings(["w"]),
                    Image(PNG + b"x", caption="c"),
                ],
            )
        ],
    )
    assert "<title>T &lt;1&gt;</title>" in html and 'id="a---b"' in html
    body = html[html.index("<h2>") :]
    order = [body.index(s) for s in ("p &lt;i&gt;", "<td>&lt;c&gt;</td>", "<li>w</li>", "<img")]
    assert order == sorted(order)
    assert 'data-images="1"' in html


@pytest.mark.filterwarnings("ignore")
def test_end_to_end_identify_mcmc_resume_report(tmp_path, capsys):
    """A synthetic chirp: `diffsim identify --mcmc`, interrupted and resumed, then the report."""
    truth = VISCOUS_CHIRP_TRUTH
    rec = tmp_path / "chirp.mcap"
    write_viscous_chirp(rec, duration=2.0, rate=200.0)
    path = tmp_path / "model.json"
    base = ["identify", str(rec), "--friction", "viscous", "-o", str(path), "--mcmc", "--seed", "3"]
    assert main(base + ["--steps", "150", "--keep-checkpoint"]) == 0
    checkpoint = tmp_path / "model.mcmc-checkpoint.npz"
    with np.load(checkpoint) as f:
        assert f["chain"].shape[0] == 150
    # Continue the same chain to 400 steps.
    assert main(base + ["--steps", "400", "--resume", "--force"]) == 0
    assert "MCMC: the chain (400 steps) is shorter" in capsys.readouterr().err
    document = json.loads(path.read_text())
    assert document["mcmc"]["resumed_from_step"] == 150 and document["mcmc"]["steps"] == 400
    with np.load(tmp_path / "model.posterior.npz") as f:
        assert list(f["names"]) == ["inertia", "damping", "offset", "noise_std.chirp"]
        samples = f["samples"]
    assert samples.shape == (document["mcmc"]["samples"], 4)
    for i, (name, value) in enumerate(truth.items()):
        p = document["parameters"][name]["posterior"]
        assert p["mean"] == pytest.approx(float(samples[:, i].mean()))
        assert p["q05"] < p["q50"] < p["q95"]
        assert abs(p["mean"] - value) < 5 * p["std"] + 0.02 * value
        # The posterior agrees with the least-squares (Gauss-Newton) standard deviation.
        assert p["std"] == pytest.approx(document["parameters"][name]["std"], rel=0.5)
    assert set(document["mcmc"]["autocorrelation_time"]) == {
        "inertia",
        "damping",
        "offset",
        "noise_std.chirp",
    }
    out = tmp_path / "report.html"
    assert main(["report", str(path), "-o", str(out)]) == 0
    html = out.read_text()
    assert len(_images(html)) == 5  # overlay, Bode, corner, trace plots, predictive band
    assert "posterior mean" in html
