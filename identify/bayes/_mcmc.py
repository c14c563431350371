"""emcee's affine-invariant ensemble sampler, its diagnostics, and checkpoints to resume from.

`run_chain(log_prob, initial, steps=...)` drives `emcee.EnsembleSampler(vectorize=True)`: the
log-posterior takes every walker of a move in one call (a jitted `vmap`, see
`identify.bayes._log_posterior`), its walkers sharded over every device by `sharded_log_prob`.
The moves are a differential-evolution mixture (emcee's DEMove 0.8, a snooker move 0.2, as
emcee's documentation suggests for unimodal targets): on a correlated
Gaussian their autocorrelation time is a third of the default stretch move's (12 against 38
steps, 3 dimensions, 32 walkers), so a third of the steps for the same effective samples;
`moves="stretch"` keeps emcee's default. The snooker move is `SnookerMove` here, not emcee's
`DESnookerMove`: emcee 3.1.6's projects on delta / sqrt(|delta|), not the unit vector, and takes
half the Metropolis factor (|q - z| / |s - z|)^(d - 1) (fixed upstream in dfm/emcee#531, not
released): it does not keep the target, and narrowed a Student-t posterior's std by 5 % at
32 x 4000 steps (issue 19), 5 times the Monte Carlo error. Diagnostics follow emcee's documentation:

- acceptance fraction of each walker (0.2 to 0.5 is healthy);
- integrated autocorrelation time tau of each parameter (`emcee.autocorr.integrated_time`,
  Goodman and Weare / Sokal's windowed estimator, on the walkers' mean);
- burn-in = ceil(2 max tau) steps discarded, thinning by max(1, floor(min tau / 2));
- effective sample size walkers (steps - burn-in) / tau per parameter;
- a warning when the chain is shorter than 50 max tau, where tau itself is not yet reliable.
  `steps="auto"` runs in blocks until it is not (and tau has settled to 2 %).

Checkpoints: every `checkpoint_every` steps, on Ctrl-C and at the end, the chain, its
log-probabilities, acceptance counts and the sampler's random state are written atomically
(temporary file, then rename) to one `.npz`. `resume=True` rebuilds emcee's backend from it and
continues the same chain: the continuation is the chain an uninterrupted run would have drawn.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import emcee
import numpy as np
from jax.sharding import Mesh

from diffsim import InputError
from diffsim._batch import batch_mesh, gather, shard_batch
from diffsim._files import atomic_open, read_npz
from diffsim._interrupt import deferred_interrupt

from ._log_posterior import LogPosterior, batch_function

MIN_TAUS = 50  # a chain shorter than this many autocorrelation times is flagged
_AUTO_BLOCK = 500
_SETTLED = 0.02


@dataclasses.dataclass(frozen=True)
class Chain:
    """A finished (or interrupted) run: the whole chain and what it says of itself.

    chain [steps, walkers, theta] and log_prob [steps, walkers] include the burn-in.
    """

    chain: np.ndarray
    log_prob: np.ndarray
    acceptance: np.ndarray  # [walkers]
    tau: np.ndarray  # [theta], in steps
    burn: int
    thin: int
    ess: np.ndarray  # [theta]
    warnings: list[str]
    wall_time: float
    resumed_from: int  # steps already in the checkpoint when this run began
    converged: bool

    @property
    def steps(self) -> int:
        return int(self.chain.shape[0])

    @property
    def walkers(self) -> int:
        return int(self.chain.shape[1])

    def samples(self) -> np.ndarray:
        """Kept samples, burn-in discarded and thinned, walkers flattened [n, theta]."""
        kept = self.chain[self.burn :: self.thin]
        return kept.reshape(-1, self.chain.shape[2])

    def diagnostics(self, names: Sequence[str]) -> dict:
        """The JSON-able diagnostics (MODEL.json's "mcmc" key)."""
        return {
            "sampler": "emcee.EnsembleSampler, vectorized JAX log-posterior",
            "walkers": self.walkers,
            "steps": self.steps,
            "burn_in": self.burn,
            "thin": self.thin,
            "samples": int(self.samples().shape[0]),
            "acceptance_fraction": float(np.mean(self.acceptance)),
            "acceptance_fraction_range": [
                float(self.acceptance.min()),
                float(self.acceptance.max()),
            ],
            "autocorrelation_time": dict(zip(names, map(float, self.tau), strict=True)),
            "effective_sample_size": dict(zip(names, map(float, self.ess), strict=True)),
            "steps_per_autocorrelation_time": float(self.steps / max(self.tau.max(), 1e-12)),
            "converged": self.converged,
            "resumed_from_step": self.resumed_from,
            "wall_time": self.wall_time,
            "warnings": list(self.warnings),
        }


def autocorrelation_time(chain: np.ndarray) -> np.ndarray:
    """emcee's integrated autocorrelation time of each parameter [theta], without its
    "chain too short" refusal (we warn instead)."""
    if chain.shape[0] < 2:
        return np.full(chain.shape[2], np.nan)
    return np.asarray(emcee.autocorr.integrated_time(chain, tol=0, quiet=True))


def diagnose(
    chain: np.ndarray, accepted: np.ndarray, names: Sequence[str]
) -> tuple[np.ndarray, int, int, np.ndarray, list[str]]:
    """(tau, burn-in, thin, effective sample size, warnings) of a chain [steps, walkers, theta]."""
    steps, walkers, _ = chain.shape
    tau = autocorrelation_time(chain)
    finite = np.where(np.isfinite(tau), tau, float(steps))
    burn = min(int(math.ceil(2 * finite.max())), steps // 2)
    thin = max(1, int(0.5 * finite.min()))
    ess = walkers * (steps - burn) / np.maximum(finite, 1.0)
    warnings = []
    worst = int(np.argmax(finite))
    if steps < MIN_TAUS * finite[worst]:
        need = int(math.ceil(1.2 * MIN_TAUS * finite[worst]))
        warnings.append(
            f"the chain ({steps} steps) is shorter than {MIN_TAUS} autocorrelation times "
            f"(tau = {finite[worst]:.1f} steps for {names[worst]}): its estimates, tau included, "
            f"are not reliable; run longer (steps={need}, or steps='auto')"
        )
    acceptance = accepted / max(steps, 1)
    if np.mean(acceptance) < 0.1 or np.mean(acceptance) > 0.7:
        warnings.append(
            f"the mean acceptance fraction {np.mean(acceptance):.2f} is outside 0.1 to 0.7: "
            "the posterior is far from what the stretch move suits (multimodal or very narrow)"
        )
    stuck = np.flatnonzero(acceptance < 0.02)
    if stuck.size and np.mean(acceptance) >= 0.1:
        warnings.append(
            f"{stuck.size} of {walkers} walkers accepted under 2 % of their moves (stuck walkers)"
        )
    return tau, burn, thin, ess, warnings


# -- the walkers over the devices ----------------------------------------------------------------


def sharded_log_prob(
    posterior: LogPosterior, batch: int, mesh: Mesh | None = None
) -> Callable[[np.ndarray], np.ndarray]:
    """`batch_function(posterior, batch)` with each call's walkers laid along a 1-D device
    mesh (default: all devices), so every device evaluates its slice of the ensemble.

    The batch is padded (`batch_function` repeats the last walker) to a multiple of the
    device count, so any even number of walkers runs on any number of devices; on one device
    this is `batch_function` itself.
    """
    mesh = batch_mesh() if mesh is None else mesh
    size = mesh.devices.size
    if size == 1:
        return batch_function(posterior, batch)
    return batch_function(_Sharded(posterior, mesh), -(-batch // size) * size)


@dataclasses.dataclass(frozen=True)
class _Sharded:
    """A log-posterior whose `batched` places the walker axis on the mesh first: a wrapper,
    so `identify.bayes._log_posterior` stays device-agnostic."""

    posterior: LogPosterior
    mesh: Mesh

    def batched(self, thetas):
        return gather(self.posterior.batched(shard_batch(thetas, self.mesh)))


# -- checkpoints --------------------------------------------------------------------------------


def _fingerprint(names: Sequence[str], walkers: int, problem: str = "") -> str:
    return (
        f"walkers={walkers};theta=" + ",".join(names) + (f";problem={problem}" if problem else "")
    )


def write_checkpoint(
    path: Path, backend: emcee.backends.Backend, names, seed: int, problem: str = ""
) -> None:
    """The backend's chain and random state, atomically (`diffsim._files.atomic_open`)."""
    it = backend.iteration
    name, keys, pos, has_gauss, cached = backend.random_state
    with atomic_open(path, "wb", force=True, immediate=True) as f:
        np.savez(
            f,
            chain=backend.chain[:it],
            log_prob=backend.log_prob[:it],
            accepted=backend.accepted,
            random_name=np.array(name),
            random_keys=np.asarray(keys),
            random_position=np.array(pos),
            random_gauss=np.array([has_gauss, cached], dtype=np.float64),
            fingerprint=np.array(_fingerprint(names, backend.nwalkers, problem)),
            seed=np.array(seed),
        )


# Every array a checkpoint holds: (dtype kinds, shape as a function of steps, walkers, theta).
_CHECKPOINT = {
    "chain": ("f", lambda s, w, d: (s, w, d)),
    "log_prob": ("f", lambda s, w, d: (s, w)),
    "accepted": ("fiu", lambda s, w, d: (w,)),
    "random_name": ("U", lambda s, w, d: ()),
    "random_keys": ("iu", lambda s, w, d: (624,)),
    "random_position": ("iu", lambda s, w, d: ()),
    "random_gauss": ("f", lambda s, w, d: (2,)),
    "fingerprint": ("U", lambda s, w, d: ()),
}


def read_checkpoint(path: Path, names, walkers: int, problem: str = "") -> emcee.backends.Backend:
    """An emcee backend holding the checkpoint's chain, ready for the sampler to continue;
    `InputError` if it is missing, unreadable, of another problem, or corrupt (a missing
    array, a wrong shape, NaN in the chain)."""
    if not Path(path).exists():
        raise InputError("no checkpoint to resume from", path=path)
    data = read_npz(path, "checkpoint")
    for key, (kinds, _) in _CHECKPOINT.items():
        if key not in data or data[key].dtype.kind not in kinds:
            raise InputError(f"not a readable checkpoint ({key!r} is missing or wrong)", path=path)
    found, expected = str(data["fingerprint"]), _fingerprint(names, walkers, problem)
    if found.split(";problem=")[0] != expected.split(";problem=")[0]:
        raise InputError(
            f"the checkpoint was written for another problem ({found.split(';problem=')[0]}), "
            f"not {expected.split(';problem=')[0]}; drop resume (or match walkers) to start anew",
            path=path,
            parameter=("resume", "walkers"),
        )
    if found != expected:
        raise InputError(
            "the checkpoint was written from other data, model or options (the recordings, "
            "friction, fixed or bounded parameters, priors or seed differ); drop resume to "
            "start anew",
            path=path,
            parameter="resume",
        )
    if data["chain"].ndim != 3:
        raise InputError(
            "not a readable checkpoint ('chain' is not [steps, walkers, theta])", path=path
        )
    steps = data["chain"].shape[0]
    for key, (_, shape) in _CHECKPOINT.items():
        if data[key].shape != shape(steps, walkers, len(names)):
            raise InputError(f"not a readable checkpoint ({key!r} has a wrong shape)", path=path)
    if not (np.all(np.isfinite(data["chain"])) and not np.any(np.isnan(data["log_prob"]))):
        raise InputError("not a usable checkpoint (its chain holds NaN or inf)", path=path)
    backend = emcee.backends.Backend()
    steps, nwalkers, ndim = data["chain"].shape
    backend.reset(nwalkers, ndim)
    backend.chain = data["chain"]
    backend.log_prob = data["log_prob"]
    backend.accepted = data["accepted"]
    backend.iteration = int(steps)
    has_gauss, cached = data["random_gauss"]
    backend.random_state = (
        str(data["random_name"]),
        data["random_keys"].astype(np.uint32),
        int(data["random_position"]),
        int(has_gauss),
        float(cached),
    )
    return backend


# -- the run ------------------------------------------------------------------------------------


def run_chain(
    log_prob: Callable[[np.ndarray], np.ndarray],
    initial: np.ndarray,
    *,
    names: Sequence[str],
    steps: int | str = 2000,
    seed: int = 0,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    checkpoint_every: int = 100,
    max_steps: int = 100_000,
    progress: Callable[[ChainProgress], None] | None = None,
    moves: str = "de",
    say: Callable[[str], None] | None = None,
    problem: str = "",
) -> Chain:
    """Sample until the chain holds `steps` steps (all of them, counting a resumed part), or,
    with `steps="auto"`, until it spans 50 autocorrelation times (at most `max_steps`).

    Args:
        log_prob: [walkers, theta] -> [walkers] (emcee's `vectorize=True` convention).
        initial: the walkers' start [walkers, theta] (ignored when resuming).
        names: a name per coordinate (for diagnostics and the checkpoint's fingerprint).
        seed: seeds emcee's random state (a resumed chain keeps its own).
        checkpoint: the `.npz` file to save to (and resume from).
        progress: called after every step with a `ChainProgress` (steps, target, acceptance,
            tau) for a display; None: a line per checkpoint through `say` instead.
        moves: "de" (differential evolution mixture) or "stretch" (emcee's default).
        say: where messages go; None: nowhere (the library prints nothing).
        problem: a digest of the data, model and options (`diffsim._fingerprint`), kept in
            the checkpoint: a resume of another problem is refused.
    """
    started = time.perf_counter()
    say = say or (lambda message: None)
    walkers, ndim = initial.shape
    auto = steps == "auto"
    if not auto and (not isinstance(steps, int) or steps < 1):
        raise InputError(f"steps {steps!r} must be a positive integer or 'auto'", parameter="steps")
    path = None if checkpoint is None else Path(checkpoint)
    backend = None
    if resume:
        if path is None:
            raise InputError("resume needs a checkpoint file", parameter=("resume", "checkpoint"))
        backend = read_checkpoint(path, names, walkers, problem)
        say(f"resuming {backend.iteration} steps from {path}")
    sampler = emcee.EnsembleSampler(
        walkers, ndim, log_prob, moves=_moves(moves), vectorize=True, backend=backend
    )
    done = sampler.iteration
    if backend is None:
        sampler._random.seed(seed)  # emcee's own RandomState: the global numpy one is left alone
    if done:
        state = sampler.get_last_sample()
    else:
        state = emcee.State(
            np.asarray(initial, dtype=np.float64), random_state=sampler.random_state
        )
    target = max_steps if auto else int(steps)
    converged, old_tau = _auto_rule_so_far(sampler.get_chain()) if auto and done else (False, None)
    with _Progress(progress, None if auto else target) as bar, deferred_interrupt() as ctrl_c:
        try:
            while sampler.iteration < target:
                # auto: blocks end at multiples of _AUTO_BLOCK steps, so that a resumed chain
                # meets the stopping rule where the uninterrupted one did.
                block = _AUTO_BLOCK - sampler.iteration % _AUTO_BLOCK if auto else target
                block = min(block, target - sampler.iteration)
                if converged:
                    break
                for last in sampler.sample(state, iterations=block, store=True):
                    state, it = last, sampler.iteration
                    bar.update(it, sampler)
                    if path is not None and it % checkpoint_every == 0:
                        write_checkpoint(path, sampler.backend, names, seed, problem)
                        if progress is None:  # a display shows it; a log says what a kill keeps
                            say(f"checkpoint: {it} steps -> {path}")
                    ctrl_c.check()  # between steps: not inside emcee's call of log_prob
                if auto:
                    converged, old_tau = _auto_rule(sampler.get_chain(), old_tau)
                    if progress is None and np.isfinite(old_tau).any():  # a display shows it
                        say(
                            f"auto length: {sampler.iteration} steps, tau "
                            f"{np.nanmax(old_tau):.1f}: target 50 tau = "
                            f"{math.ceil(MIN_TAUS * np.nanmax(old_tau))} steps, once tau changes "
                            f"by under {_SETTLED:.0%} a block"
                        )
                    if converged:
                        break
        except KeyboardInterrupt as e:
            if path is not None and sampler.iteration:
                write_checkpoint(path, sampler.backend, names, seed, problem)
                # The message is the one line a command prints for the interruption; the type
                # (Ctrl-C, or a SIGTERM's subclass) sets the exit code.
                raise type(e)(f"{sampler.iteration} steps saved to {path}") from None
            raise
    if path is not None:
        write_checkpoint(path, sampler.backend, names, seed, problem)
    chain = sampler.get_chain()
    tau, burn, thin, ess, warnings = diagnose(chain, sampler.backend.accepted, names)
    if auto and not converged:
        warnings.append(f"steps='auto' stopped at the limit of {max_steps} steps before 50 tau")
    if not auto:
        converged = not any("autocorrelation times" in w for w in warnings)
    return Chain(
        chain=chain,
        log_prob=sampler.get_log_prob(),
        acceptance=sampler.backend.accepted / max(sampler.iteration, 1),
        tau=tau,
        burn=burn,
        thin=thin,
        ess=ess,
        warnings=warnings,
        wall_time=time.perf_counter() - started,
        resumed_from=done,
        converged=converged,
    )


def _auto_rule(chain: np.ndarray, old_tau: np.ndarray | None) -> tuple[bool, np.ndarray]:
    """`--steps auto`'s stopping rule at the end of a block: (stop, tau to compare the next
    block's with). Stop once the chain spans MIN_TAUS autocorrelation times and tau has
    settled to _SETTLED of the last block's."""
    tau = autocorrelation_time(chain)
    settled = old_tau is not None and np.all(np.abs(tau - old_tau) < _SETTLED * tau)
    stop = bool(np.all(np.isfinite(tau)) and chain.shape[0] >= MIN_TAUS * tau.max() and settled)
    return stop, tau


def _auto_rule_so_far(chain: np.ndarray) -> tuple[bool, np.ndarray | None]:
    """The stopping rule replayed at every block end a resumed chain has passed: its state
    is then the uninterrupted run's at the same step."""
    stop, tau = False, None
    for end in range(_AUTO_BLOCK, chain.shape[0] + 1, _AUTO_BLOCK):
        stop, tau = _auto_rule(chain[:end], tau)
        if stop:
            break
    return stop, tau


class SnookerMove(emcee.moves.RedBlueMove):
    """ter Braak and Vrugt's (2008) snooker update: along the line through the walker s and a
    random walker z of the complement, by gamma times the projection of the difference of two
    more on that line's unit vector e; accepted with the factor (|q - z| / |s - z|)^(d - 1)."""

    def __init__(self, gamma: float = 1.7):
        self.gamma = gamma
        super().__init__(nsplits=4)

    def get_proposal(self, s, c, random):
        walkers, ndim = s.shape
        sizes = list(map(len, c))
        q = np.empty_like(s)
        log_factor = np.empty(walkers, dtype=np.float64)
        for i in range(walkers):
            w = np.array([c[j][random.randint(sizes[j])] for j in range(3)])
            random.shuffle(w)
            z, z1, z2 = w
            delta = s[i] - z
            norm = np.linalg.norm(delta)
            e = delta / norm
            q[i] = s[i] + self.gamma * e * np.dot(e, z1 - z2)
            log_factor[i] = (ndim - 1.0) * (np.log(np.linalg.norm(q[i] - z)) - np.log(norm))
        return q, log_factor


def _moves(name: str):
    if name == "stretch":
        return None
    if name == "de":
        return [(emcee.moves.DEMove(), 0.8), (SnookerMove(), 0.2)]
    raise ValueError(f"moves {name!r} is not 'de' or 'stretch'")


@dataclasses.dataclass(frozen=True)
class ChainProgress:
    """Where a running chain stands, after a step (for a progress display)."""

    step: int  # steps in the chain, a resumed part included
    target: int | None  # the steps asked for; for "auto", 50 tau once tau is estimated (it
    # may lie behind `step`: "auto" also waits for tau to settle)
    auto: bool  # the target is learnt (steps="auto"): it moves as tau does
    acceptance: float  # mean acceptance fraction so far
    tau: float  # the largest integrated autocorrelation time so far [steps]; nan at first


class _Progress:
    """Calls `callback` with a `ChainProgress` after each step; tau is re-estimated every
    max(50, steps / 10) steps (it costs a pass over the chain)."""

    def __init__(self, callback: Callable[[ChainProgress], None] | None, total: int | None):
        self.callback, self.total = callback, total
        self._tau, self._tau_at = math.nan, 0

    def __enter__(self):
        return self

    def update(self, iteration: int, sampler: emcee.EnsembleSampler) -> None:
        if self.callback is None:
            return
        if iteration - self._tau_at >= max(50, iteration // 10):
            self._tau_at = iteration
            tau = autocorrelation_time(sampler.get_chain())
            self._tau = float(np.nanmax(tau)) if np.isfinite(tau).any() else math.nan
        target = self.total
        if target is None and math.isfinite(self._tau):
            target = int(math.ceil(MIN_TAUS * self._tau))  # may lie behind: tau not yet settled
        acceptance = float(np.mean(sampler.backend.accepted)) / max(iteration, 1)
        self.callback(ChainProgress(iteration, target, self.total is None, acceptance, self._tau))

    def __exit__(self, *exc):
        return False
