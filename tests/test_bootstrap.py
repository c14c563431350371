"""The residual bootstrap (`identify.lsq._bootstrap`): the block resampler keeps the residuals'
autocorrelation, and on a smooth fit (viscous friction, white noise) the bootstrap spread
equals the Gauss-Newton one within its sampling error, with no bias; end to end through
`diffsim identify --bootstrap`."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim as ds
from diffsim._cli import main
from diffsim._mcap import write_recording
from identify import identify, trial_data
from identify._data import local_states
from identify.lsq import _bootstrap

TRUTH = {"inertia": 0.07, "damping": 0.4}
NOISE = 2e-3  # [rad]: white, no quantisation
REPLICATES = 48
SEEDS = 16  # independent noise draws the bootstrap spread is checked against


def _lag1(x: np.ndarray) -> float:
    x = x - x.mean()
    return float(x[1:] @ x[:-1] / (x @ x))


def _ar1(rho: float, n: int, rng) -> np.ndarray:
    e = rng.standard_normal(n) * np.sqrt(1 - rho**2)
    out = np.empty(n)
    out[0] = rng.standard_normal()
    for i in range(1, n):
        out[i] = rho * out[i - 1] + e[i]
    return out


@pytest.mark.parametrize("block", [50, 400])
def test_moving_blocks_keep_the_lag_one_autocorrelation(block):
    rng = np.random.default_rng(0)
    series = _ar1(0.9, 200_000, rng)
    resampled = _bootstrap.moving_blocks(series, block, rng)
    assert resampled.shape == series.shape
    # Pairs across a block joint are independent: lag 1 keeps (L - 1) / L of rho.
    assert _lag1(resampled) == pytest.approx(0.9 * (block - 1) / block, abs=0.01)
    assert resampled.std() == pytest.approx(series.std(), rel=0.05)
    # Blocks of one sample (an i.i.d. bootstrap) lose it: the check above can fail.
    assert abs(_lag1(_bootstrap.moving_blocks(series, 1, rng))) < 0.01


def test_a_replicate_is_the_truth_plus_a_centred_block_resample_on_the_segment_rows():
    # The chirp's shooting segments (rows of ticks + 1 samples; a row's last is the next's first).
    fit = identify([_chirp(2)], friction="viscous").chosen
    problem = fit.problem.problems[0]
    data = trial_data(_chirp(2))
    segments, width = problem.measured.shape
    truth = np.linspace(0.0, 1.0, len(data))
    e = 1e-6 * np.arange(float(len(data)))  # residual i at sample i
    rng = np.random.default_rng(3)
    ((rows, q0, v0),) = _bootstrap.replicate([truth], [e], [problem], [data], [7], 1.0, rng)
    assert rows.shape == (segments, width)
    flat = np.concatenate([rows[:, :-1].ravel(), rows[-1, -1:]])[: len(data)]
    np.testing.assert_array_equal(rows[:-1, -1], rows[1:, 0])  # one sample, one value
    noise = flat - truth + e.mean()  # centred residuals, back at their indices
    runs = noise[: 7 * (len(data) // 7)].reshape(-1, 7)
    np.testing.assert_allclose(np.diff(runs, axis=1), 1e-6, atol=1e-12)  # runs of 7 samples
    # Segments start at the replicate's own smoothed states, as the main fit's at the data's.
    q, dq = local_states(flat, data.sample_period)
    starts = np.arange(segments) * (width - 1)
    np.testing.assert_allclose(q0, q[starts], rtol=1e-12)
    np.testing.assert_allclose(v0, dq[starts], rtol=1e-12)
    assert np.median(np.abs(v0 / (1 / ((len(data) - 1) * data.sample_period)) - 1)) < 0.5


def _chirp(seed: int) -> ds.Trial:
    """A 3 s torque chirp of a viscous joint, white position noise."""
    joint = ds.Joint(**TRUTH, friction="viscous")
    inputs = ds.torque_chirp(duration=3.0, f1=10.0, amplitude=1.0)
    trajectory = ds.simulate(
        joint,
        ds.controllers.Playback(),
        inputs,
        substeps=10,
        sensor=ds.Sensor(0.0, NOISE),
        key=jax.random.PRNGKey(seed),
    )
    channels = {
        "position": ds.Channel(np.asarray(trajectory.measured_position), "rad"),
        "torque": ds.Channel(np.asarray(inputs.torque), "N m"),
    }
    return ds.Trial("chirp", "chirp", "rotary", np.asarray(inputs.time), channels)


@pytest.fixture(scope="module")
def bootstrapped(tmp_path_factory):
    """`diffsim identify --bootstrap` of one chirp."""
    folder = tmp_path_factory.mktemp("boot")
    write_recording(folder / "chirp.mcap", ds.Recording((_chirp(1),)))
    out = folder / "model.json"
    args = ["identify", str(folder / "chirp.mcap"), "--friction", "viscous", "-o", str(out)]
    code = main([*args, "--bootstrap", str(REPLICATES), "--seed", "7"])
    assert code == 0
    return json.loads(out.read_text())


def test_bootstrap_spread_matches_the_spread_over_noise_seeds_on_a_smooth_fit(bootstrapped):
    doc = bootstrapped
    assert doc["uncertainty"]["estimator"] == "bootstrap+step_bias"
    assert doc["uncertainty"]["bootstrap"]["replicates"] == REPLICATES
    assert doc["uncertainty"]["bootstrap"]["failed"] == 0
    assert np.array(doc["covariance"]).shape == (3, 3)  # Gauss-Newton, kept
    # The truth of the sampling distribution: fits of independent noise draws.
    seeds = [identify([_chirp(100 + s)], friction="viscous") for s in range(SEEDS)]
    # Standard errors of sample stds (relative: 1 / sqrt(2 (n - 1))), 3 of them in log.
    allowed = 3 * np.sqrt(1 / (2 * (REPLICATES - 1)) + 1 / (2 * (SEEDS - 1)))
    for name in doc["free"]:
        entry = doc["parameters"][name]
        boot = entry["bootstrap"]
        spread = np.std([r.values[name] for r in seeds], ddof=1)
        assert abs(np.log(boot["std"] / spread)) < allowed, name
        assert abs(boot["bias"]) < 4 * spread / np.sqrt(REPLICATES), name  # smooth: none
        # The reported std and interval: the bootstrap's and the step's bias in quadrature.
        bias = doc["uncertainty"]["step_bias"][name]
        assert entry["std"] == pytest.approx(np.hypot(boot["std"], bias / 1.959963984540054))
        assert entry["ci95"] == boot["ci95_with_step_bias"]
        assert entry["interval_method"] == "bootstrap+step_bias"
        lo, hi = entry["ci95"]
        assert lo <= boot["ci95"][0] and boot["ci95"][1] <= hi
        # The basic interval is about the normal one (4 std wide, around the estimate).
        assert (hi - lo) == pytest.approx(2 * 1.96 * entry["std"], rel=0.3)
        assert lo < entry["value"] < hi
        assert boot["corrected"] == pytest.approx(entry["value"] - boot["bias"], rel=1e-12)


def test_batched_refit_equals_one_fit_of_the_same_replicate():
    from identify._identify import _FTOL
    from identify.lsq import _output_error as O

    fit = identify([_chirp(2)], friction="viscous").chosen
    p = fit.problem
    rng = np.random.default_rng(0)
    trials = [trial_data(_chirp(2))]
    truth = _bootstrap.simulated(p.x, p.param, p.problems, p.layout, trials)
    errors = _bootstrap.residuals(p.x, p.param, p.problems, p.layout)
    data = [
        _bootstrap.replicate(truth, errors, p.problems, trials, [5], 1.0, rng) for _ in range(3)
    ]
    solve = _bootstrap._solver(
        p.param, p.problems, p.layout, rtol=_FTOL, atol=1e-2, max_steps=200, chunk=2
    )
    batched = solve(np.repeat(fit.x0[None], 3, axis=0), data)  # a padded second chunk
    for b in range(3):
        problems = tuple(
            dataclasses.replace(
                q,
                measured=jnp.asarray(m),
                start_position=jnp.asarray(s0),
                start_velocity=jnp.asarray(v0),
            )
            for q, (m, s0, v0) in zip(p.problems, data[b], strict=True)
        )
        one = O.fit_output_error(
            fit.x0, p.param, problems, p.layout, rtol=_FTOL, atol=1e-2, max_steps=200
        )
        # Equal up to rounding: the vmapped and the single solve are compiled apart, and their
        # roundings move the stop (steps under atol = 1e-2 std) within that tolerance.
        std = np.sqrt(np.diag(np.linalg.inv(one.hessian)))
        assert np.max(np.abs(batched.x[b] - one.x) / std) < 1e-2
        assert batched.cost[b] == pytest.approx(one.cost, rel=1e-10)
        # The world is one of the model's own trajectories: its truth costs the resampled
        # errors alone, and a least-squares refit ends below that (by about chi^2 n / 2).
        floor = _bootstrap.truth_cost(data[b], truth, p.problems)
        assert 0 < floor - one.cost < 3 * one.x.size


@pytest.mark.parametrize(
    ("option", "message"),
    [(["--bootstrap", "-3"], "--bootstrap -3"), (["--bootstrap", "1"], "at least 2"),
     (["--bootstrap", "4", "--bootstrap-block", "0"], "--bootstrap-block 0")],
)  # fmt: skip
def test_bad_bootstrap_options_exit_2_naming_them_and_write_nothing(
    tmp_path, capsys, option, message
):
    write_recording(tmp_path / "chirp.mcap", ds.Recording((_chirp(3),)))
    out = tmp_path / "model.json"
    args = ["identify", str(tmp_path / "chirp.mcap"), "--friction", "viscous", "-o", str(out)]
    assert main([*args, *option]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
