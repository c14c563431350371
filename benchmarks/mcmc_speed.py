"""Effective samples per second of the posterior of a 20 s chirp plus a free swing.

Side by side, in one run, on the same posterior (the log-posterior of
`identify.bayes._log_posterior` of a Coulomb-friction joint with gravity, identified from synthetic data):

1. emcee, the vectorized JAX log-posterior: all walkers of a move in one jitted `vmap` call;
2. emcee, a numpy-loop log-posterior of the same model: one walker per call, a Python loop over
   ticks and substeps in plain floats (the fastest plain-Python loop). It is checked to give the
   JAX values to 1e-9, so with the same seed emcee draws the same chain from it (checked on the
   steps it runs): its effective samples per step are the JAX chain's, and only its time per
   step is measured, over `--numpy-steps` steps;
3. NUTS (numpyro, the optional extra `nuts`), on the same JAX log-posterior, if installed;
4. the time from command to finished report: `diffsim identify ... --mcmc` then `diffsim report`.

Effective sample size: walkers (steps - burn-in) / tau (emcee's estimator) for emcee, numpyro's
for NUTS; the minimum over the physical parameters and noise scales. Prints a markdown table.

    python benchmarks/mcmc_speed.py [--steps 1000] [--numpy-steps 2] [--nuts-samples 200]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import emcee  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _numpy_reference  # noqa: E402

import diffsim  # noqa: E402
import identify  # noqa: E402
from identify.bayes import _mcmc  # noqa: E402
from identify.bayes._start import prepare  # noqa: E402

TRUTH = {"inertia": 0.05, "damping": 0.2, "coulomb": 0.1, "gravity": 0.5}


def recording(chirp: float, swing: float, noise: float) -> diffsim.Recording:
    """A torque chirp (horizontal) and a free swing (gravity), 1 kHz, Gaussian noise."""

    def model(gravity: float):
        parameters = dict(TRUTH, gravity=gravity)
        return diffsim.parse_model(
            {
                "version": 1,
                "joint": "rotary",
                "friction": "coulomb",
                "parameters": {n: {"value": v} for n, v in parameters.items()},
                "sensor": {"resolution": 0.0, "noise_std": noise},
            }
        )

    options = {"duration": chirp, "amplitude": 0.5, "f0": 0.1, "f1": 10.0}
    a = diffsim.synthetic_recording(model(0.0), ["chirp"], seed=1, options=options)
    b = diffsim.synthetic_recording(
        model(TRUTH["gravity"]),
        ["free_swing"],
        seed=2,
        options={"duration": swing, "initial_position": 1.0},
    )
    return diffsim.Recording(a.trials + b.trials, {"source": "benchmarks/mcmc_speed.py"})


# -- the numpy-loop log-posterior ------------------------------------------------------------------

_LOG2 = math.log(2.0)


def _softplus(x):
    return max(x, 0.0) + math.log1p(math.exp(-abs(x)))


def _sigmoid(x):
    return 1 / (1 + math.exp(-x)) if x >= 0 else math.exp(x) / (1 + math.exp(x))


def _log_density(d, p, a, b):
    if d == "uniform":
        return -math.log(b - a) if a <= p <= b else -math.inf
    if d == "log-uniform":
        return -math.log(p) - math.log(math.log(b / a)) if a <= p <= b else -math.inf
    if d == "normal":
        return -0.5 * ((p - a) / b) ** 2 - math.log(b) - 0.5 * math.log(2 * math.pi)
    if d == "log-normal":
        if p <= 0:
            return -math.inf
        return (
            -0.5 * ((math.log(p) - math.log(a)) / b) ** 2
            - math.log(b * p)
            - 0.5 * math.log(2 * math.pi)
        )
    if d == "half-normal":
        return (
            -0.5 * (p / a) ** 2 - math.log(a) + 0.5 * math.log(2 / math.pi) if p >= 0 else -math.inf
        )
    raise ValueError(d)


class NumpyLogPosterior:
    """The same log-posterior in numpy and Python floats (Coulomb or viscous friction, open-loop
    playback, gravity): one theta per call, as emcee's default (non-vectorized) mode calls it."""

    def __init__(self, posterior, *, vectorised: bool = False):
        param, model = posterior.param, posterior.residuals
        self.vectorised = vectorised
        assert model.layout.friction in ("coulomb", "viscous")
        self.free, self.kinds = param.free, param.kinds
        self.scale, self.center, self.low, self.high = (
            np.asarray(a).tolist() for a in (param.scale, param.center, param.low, param.high)
        )
        self.fixed = dict(zip(param.fixed, np.asarray(param.fixed_values).tolist(), strict=True))
        self.substeps = model.layout.substeps
        self.sizes = model.layout.sizes
        self.trials = []
        for p in model.problems:
            assert isinstance(p.controller, diffsim.controllers.Playback)
            self.trials.append(
                {
                    "torque": np.asarray(p.inputs.torque).tolist(),
                    "torque_rows": np.asarray(p.inputs.torque),
                    "period": p.inputs.sample_period,
                    "start_position": np.asarray(p.start_position),
                    "start_velocity": np.asarray(p.start_velocity),
                    "position_scale": float(p.position_scale),
                    "velocity_scale": float(p.velocity_scale),
                    "measured": np.asarray(p.measured),
                    "weight": np.asarray(p.weight),
                    "mask": np.asarray(p.weight) > 0,
                    "gap_q": float(p.continuity_position),
                    "gap_v": float(p.continuity_velocity),
                    "gravity": p.gravity,
                    "offset": p.position_offset,
                    "segments": p.segments,
                }
            )
        self.noise = np.asarray(posterior.noise).tolist()
        self.prior = list(
            zip(
                posterior.prior.distributions,
                np.asarray(posterior.prior.a).tolist(),
                np.asarray(posterior.prior.b).tolist(),
                strict=True,
            )
        )
        self.family, self.dof = posterior.noise_family, posterior.dof
        self.k = len(self.free)
        self.held = None if posterior.held is None else np.asarray(posterior.held)
        array = lambda a: None if a is None else np.asarray(a)
        self.profile, self.anchor = array(posterior.profile), array(posterior.anchor)
        self.adjust = array(posterior.adjust)
        # s_c, the residual RMS at the optimum dividing each channel's (trial's) continuity
        # gaps, as the JAX log-posterior weighs them (`LogPosterior.scaled_gaps`).
        channels = len(self.trials)
        gap_scale = posterior.gap_scale
        self.gap_scale = [1.0] * channels if gap_scale is None else np.asarray(gap_scale).tolist()

    def _physical(self, x):
        values, log_jacobian = dict(self.fixed), 0.0
        for i, (name, kind) in enumerate(zip(self.free, self.kinds, strict=True)):
            s, c = self.scale[i], self.center[i]
            if kind == "log":
                p = s * math.exp(x[i])
                log_jacobian += math.log(p)
            elif kind == "softplus":
                p = s * _softplus(x[i]) / _LOG2
                log_jacobian += math.log(s * _sigmoid(x[i]) / _LOG2)
            elif kind == "linear":
                p = c + s * x[i]
                log_jacobian += math.log(abs(s))
            else:
                lo, hi = self.low[i], self.high[i]
                sig = _sigmoid(x[i])
                p = lo + (hi - lo) * sig
                log_jacobian += math.log((hi - lo) * sig * (1 - sig))
            values[name] = p
        return values, log_jacobian

    def _segment(self, v, torque, q, w, period):
        """Positions at the start of each tick [ticks + 1], and the last tick's velocity."""
        h = period / self.substeps
        inertia, damping, slip = v["inertia"], v["damping"], v.get("coulomb", 0.0)
        offset, gravity, angle = v.get("offset", 0.0), v["_gravity"], v.get("gravity_angle", 0.0)
        sin, xp = math.sin, _numpy_reference.SCALAR
        out = []
        for u in torque[:-1]:
            out.append(q)
            u = u - offset
            for _ in range(self.substeps):
                # No sine where gravity does not act (the JAX joint drops the term too).
                load = u - gravity * sin(q - angle) if gravity else u
                w = _numpy_reference.substep(xp, w, load, slip, slip, inertia, damping, h)
                q = q + h * w
        out.append(q)
        return out, w

    def _segments(self, v, torque, q, w, period):
        """Every segment of a trial at once, numpy arrays [segments]: positions at the start
        of each tick [segments, ticks + 1], and each segment's last velocity [segments]."""
        h = period / self.substeps
        inertia, damping, slip = v["inertia"], v["damping"], v.get("coulomb", 0.0)
        offset, gravity, angle = v.get("offset", 0.0), v["_gravity"], v.get("gravity_angle", 0.0)
        torque, xp = np.asarray(torque) - offset, _numpy_reference.ARRAY
        out = np.empty(torque.shape)
        for i in range(torque.shape[1] - 1):
            out[:, i] = q
            u = torque[:, i]
            for _ in range(self.substeps):
                load = u - gravity * np.sin(q - angle) if gravity else u
                w = _numpy_reference.substep(xp, w, load, slip, slip, inertia, damping, h)
                q = q + h * w
        out[:, -1] = q
        return out, w

    def __call__(self, theta) -> float:
        theta = np.asarray(theta, dtype=float).tolist()
        k, m = self.k, 0 if self.held is not None else sum(self.sizes)
        x, u = theta[:k], theta[k + m :]
        values, log_jacobian = self._physical(x)
        # The likelihood's point: the curvature adjustment x* + C (x - x*), and the nuisance
        # sampled, held, or along its linearised profile z* + S (x - x*).
        at = x if self.adjust is None else self.anchor + self.adjust @ (np.array(x) - self.anchor)
        if self.held is None:
            z = theta[k : k + m]
        elif self.profile is None:
            z = self.held.tolist()
        else:
            z = (self.held + self.profile @ (np.asarray(at) - self.anchor)).tolist()
        likelihood_values = self._physical(list(at))[0] if self.adjust is not None else values
        log_likelihood, start = 0.0, 0
        for c, t in enumerate(self.trials):
            zt, s = z[start : start + self.sizes[c]], t["segments"]
            start += self.sizes[c]
            q0 = t["start_position"] + t["position_scale"] * np.array(zt[:s])
            v0 = t["start_velocity"] + t["velocity_scale"] * np.array(zt[s : 2 * s])
            offset = t["position_scale"] * zt[2 * s] if t["offset"] else 0.0
            v = likelihood_values
            v["_gravity"] = v.get("gravity", 0.0) if t["gravity"] else 0.0
            if self.vectorised:
                position, ends = self._segments(v, t["torque_rows"], q0, v0, t["period"])
            else:
                rows, ends = [], []
                for j in range(s):
                    row, end_velocity = self._segment(
                        v, t["torque"][j], float(q0[j]), float(v0[j]), t["period"]
                    )
                    rows.append(row)
                    ends.append(end_velocity)
                position = np.array(rows)
            r = ((position + offset - t["measured"]) * t["weight"])[t["mask"]] / math.exp(u[c])
            if self.family == "gaussian":
                log_f = -0.5 * r**2 - 0.5 * math.log(2 * math.pi)
            else:
                nu = self.dof
                constant = (
                    math.lgamma((nu + 1) / 2) - math.lgamma(nu / 2) - 0.5 * math.log(nu * math.pi)
                )
                log_f = constant - 0.5 * (nu + 1) * np.log1p(r**2 / nu)
            log_likelihood += float(np.sum(log_f)) - r.size * u[c]
            gap_q = (position[:-1, -1] - q0[1:]) * t["gap_q"] / self.gap_scale[c]
            gap_v = (np.array(ends[:-1]) - v0[1:]) * t["gap_v"] / self.gap_scale[c]
            log_likelihood -= 0.5 * float(np.sum(gap_q**2) + np.sum(gap_v**2))
        sigma = [n * math.exp(uc) for n, uc in zip(self.noise, u, strict=True)]
        sampled = [values[n] for n in self.free] + sigma
        log_prior = sum(
            _log_density(d, p, a, b) for (d, a, b), p in zip(self.prior, sampled, strict=True)
        )
        total = log_likelihood + log_prior + log_jacobian + sum(math.log(s) for s in sigma)
        return total if math.isfinite(total) else -math.inf


# -- the runs -------------------------------------------------------------------------------------


def physical_index(coordinates) -> list[int]:
    return [i for i, c in enumerate(coordinates) if not c.startswith("nuisance:")]


def run_emcee(start, steps: int):
    start.log_prob(start.initial[: len(start.initial) // 2])  # compile before the clock starts
    started = time.perf_counter()
    chain = _mcmc.run_chain(
        start.log_prob,
        start.initial,
        names=start.coordinates,
        steps=steps,
        seed=0,
        say=lambda m: None,
    )
    return chain, time.perf_counter() - started


def run_numpy(start, numpy_log_prob, steps: int):
    sampler = emcee.EnsembleSampler(
        len(start.initial), start.initial.shape[1], numpy_log_prob, moves=_mcmc._moves("de")
    )
    sampler._random.seed(0)
    started = time.perf_counter()
    sampler.run_mcmc(emcee.State(start.initial, random_state=sampler.random_state), steps)
    return sampler.get_chain(), (time.perf_counter() - started) / steps


def forward_gradient(f):
    """f with its gradient by forward mode (one JVP per coordinate, batched): for a dozen
    parameters through a long scan this is cheaper than reverse mode (2 to 3x here)."""

    @jax.custom_vjp
    def g(theta):
        return f(theta)

    def both(theta):
        basis = jnp.eye(theta.size, dtype=theta.dtype)
        values, slopes = jax.vmap(lambda v: jax.jvp(f, (theta,), (v,)))(basis)
        return values[0], slopes

    g.defvjp(both, lambda slopes, cotangent: (cotangent * slopes,))
    return g


def run_nuts(start, warmup: int, samples: int):
    try:
        import numpyro
        from numpyro.infer import MCMC, NUTS
    except ImportError:
        return None
    log_posterior = forward_gradient(start.posterior)
    kernel = NUTS(potential_fn=lambda theta: -log_posterior(theta), max_tree_depth=8)
    mcmc = MCMC(kernel, num_warmup=warmup, num_samples=samples, progress_bar=False)
    started = time.perf_counter()
    mcmc.run(
        jax.random.key(0),
        init_params=jnp.asarray(start.theta),
        extra_fields=("num_steps", "diverging"),
    )
    draws = np.asarray(jax.block_until_ready(mcmc.get_samples()))[None]  # dispatch is async
    wall = time.perf_counter() - started
    ess = numpyro.diagnostics.effective_sample_size(draws)
    extra = mcmc.get_extra_fields()
    return ess, wall, int(np.sum(extra["num_steps"])), int(np.sum(extra["diverging"]))


def command_to_report(rec: diffsim.Recording, steps: int, directory: Path) -> float | str:
    path = directory / "bench.mcap"
    diffsim.write_recording(path, rec, force=True)
    started = time.perf_counter()
    exe = [sys.executable, "-m", "diffsim"]
    identify_run = subprocess.run(
        exe
        + [
            "identify",
            str(path),
            "--friction",
            "coulomb",
            "--mcmc",
            "--steps",
            str(steps),
            "-o",
            str(directory / "model.json"),
            "--force",
        ],
        capture_output=True,
        text=True,
    )
    if identify_run.returncode:
        return f"identify --mcmc failed: {identify_run.stderr.strip().splitlines()[-1:]}"
    report = subprocess.run(
        exe
        + [
            "report",
            str(directory / "model.json"),
            "-o",
            str(directory / "report.html"),
            "--force",
        ],
        capture_output=True,
        text=True,
    )
    if report.returncode:
        return f"report failed: {report.stderr.strip().splitlines()[-1:]}"
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chirp", type=float, default=20.0, help="chirp duration [s]")
    parser.add_argument("--swing", type=float, default=5.0, help="free swing duration [s]")
    parser.add_argument("--noise", type=float, default=1e-3, help="position noise [rad]")
    parser.add_argument("--steps", type=int, default=1000, help="emcee steps (JAX)")
    parser.add_argument("--numpy-steps", type=int, default=2, help="emcee steps (numpy loop)")
    parser.add_argument("--nuts-warmup", type=int, default=200)
    parser.add_argument("--nuts-samples", type=int, default=200)
    parser.add_argument("--report-steps", type=int, default=1000, help="steps of the CLI run")
    parser.add_argument("--skip-report", action="store_true")
    parser.add_argument("--skip-nuts", action="store_true")
    args = parser.parse_args()

    rec = recording(args.chirp, args.swing, args.noise)
    t = time.perf_counter()
    result = identify.identify(rec.trials, friction="coulomb")
    identify_time = time.perf_counter() - t
    fit = result.chosen
    start = prepare(
        fit.problem,
        trial_names=tuple(tr["name"] for tr in fit.trials),
        std=fit.std,
        covariances=(fit.covariance, fit.covariance_robust),  # as `diffsim identify --mcmc`
    )
    walkers, dims = start.initial.shape
    held = 0 if start.posterior.held is None else start.posterior.held.size
    how = "held at least squares" if start.posterior.profile is None else "profiled"
    physical = physical_index(start.coordinates)
    print(
        f"least squares: {identify_time:.1f} s; {dims} sampled dimensions "
        f"({len(physical)} parameters and noise scales; {held} nuisance terms {how}), "
        f"{walkers} walkers; "
        f"{jax.devices()[0].platform}",
        flush=True,
    )

    chain, jax_wall = run_emcee(start, args.steps)
    ess = chain.ess[physical]
    per_step = jax_wall / args.steps
    jax_rate = float(ess.min()) / jax_wall
    rows = [
        (
            "emcee + vectorized JAX (jit, vmap)",
            f"{walkers} walkers",
            args.steps,
            jax_wall,
            per_step,
            float(chain.tau[physical].max()),
            float(ess.min()),
            jax_rate,
        )
    ]
    # Two numpy competitors: a plain-float loop per segment, and a numpy loop over ticks with
    # every segment of a trial in one array (they are independent given their starts); the
    # faster one is the baseline.
    numpy_rates, same = [], []
    for label, vectorised in (
        ("numpy loop, Python floats per segment", False),
        ("numpy loop, segments as arrays", True),
    ):
        numpy_log_prob = NumpyLogPosterior(start.posterior, vectorised=vectorised)
        check = start.initial[:4]
        jax_values = start.log_prob(check)
        numpy_values = np.array([numpy_log_prob(th) for th in check])
        agreement = float(np.max(np.abs(numpy_values - jax_values) / np.abs(jax_values)))
        print(f"{label} vs JAX log-posterior: max relative difference {agreement:.2e}", flush=True)
        numpy_chain, numpy_per_step = run_numpy(start, numpy_log_prob, args.numpy_steps)
        same.append(
            bool(np.allclose(numpy_chain, chain.chain[: args.numpy_steps], rtol=1e-8, atol=1e-10))
        )
        numpy_rates.append(float(ess.min()) / (numpy_per_step * args.steps))
        rows.append(
            (
                f"emcee + {label}",
                f"{walkers} walkers",
                args.numpy_steps,
                numpy_per_step * args.numpy_steps,
                numpy_per_step,
                float(chain.tau[physical].max()),
                float(ess.min()) * args.numpy_steps / args.steps,
                numpy_rates[-1],
            )
        )
    numpy_rate = max(numpy_rates)
    same = all(same)
    for row in rows:
        print(f"{row[0]}: {row[3]:.1f} s, min ESS {row[6]:.0f}, {row[7]:.3g} per s", flush=True)
    nuts = None if args.skip_nuts else run_nuts(start, args.nuts_warmup, args.nuts_samples)
    if nuts is not None:
        nuts_ess, nuts_wall, leapfrogs, divergent = nuts
        nuts_min = float(np.min(nuts_ess[physical]))
        rows.append(
            (
                "NUTS (numpyro), same JAX log-posterior",
                "1 chain",
                args.nuts_warmup + args.nuts_samples,
                nuts_wall,
                nuts_wall / (args.nuts_warmup + args.nuts_samples),
                args.nuts_samples / nuts_min,
                nuts_min,
                nuts_min / nuts_wall,
            )
        )
    print()
    print(
        "| sampler | ensemble | steps | wall [s] | s / step | max tau [steps] | min ESS | "
        "min ESS / s | vs numpy |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, ensemble, steps, wall, step, tau, e, rate in rows:
        print(
            f"| {name} | {ensemble} | {steps} | {wall:.1f} | {step:.3g} | {tau:.1f} | "
            f"{e:.0f} | {rate:.3g} | {rate / numpy_rate:.2g}x |"
        )
    print()
    print(
        f"- numpy chain equals the JAX chain on its {args.numpy_steps} steps: {same}; "
        f"JAX chain: {args.steps} steps = {args.steps / chain.tau[physical].max():.0f} tau, "
        f"acceptance {chain.acceptance.mean():.2f}"
    )
    if nuts is None:
        print("- NUTS skipped: numpyro is not installed (pip install -e '.[nuts]')")
    else:
        print(
            f"- NUTS: {args.nuts_warmup} warm-up + {args.nuts_samples} draws, "
            f"{leapfrogs} leapfrog steps and {divergent} divergent transitions in the draws "
            "(max tree depth 8, diagonal mass, forward-mode gradient); wall includes "
            "compilation and warm-up"
        )
    if not args.skip_report:
        with tempfile.TemporaryDirectory() as directory:
            seconds = command_to_report(rec, args.report_steps, Path(directory))
        text = f"{seconds:.1f} s" if isinstance(seconds, float) else seconds
        print(
            f"- command to finished report (`diffsim identify --mcmc --steps "
            f"{args.report_steps}` then `diffsim report`): {text}"
        )


if __name__ == "__main__":
    main()
