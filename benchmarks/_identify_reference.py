"""The two competitors `identify_speed.py` times diffsim's `identify` against.

- **scipy**: `scipy.optimize.least_squares` (trust-region reflective, '2-point' finite-difference
  Jacobians) on the numpy loop of `_numpy_reference` (the same semi-implicit Euler with the
  Stribeck friction and the same substeps as diffsim, open-loop torque playback, gravity in the
  free swing only). Single shooting: each trial is simulated whole from its initial state. It
  fits the eight physical parameters diffsim fits (inertia, damping, coulomb, static,
  stribeck_velocity, offset, gravity, gravity_angle) and the free swing's initial position and
  velocity; the chirp starts at its measured state (at rest). Residuals are diffsim's:
  (simulated - measured position) / the trial's noise scale, every sample.
- **mujoco.sysid**: MuJoCo's own identification toolbox (`mujoco.sysid.optimize`, its default
  'mujoco' least-squares backend with finite differences over parallel `mujoco.rollout`s) on an
  equivalent MJCF: a hinge about a horizontal axis carrying a point-like link of `mass` at
  `LEVER` below the axis (Euler integrator, timestep = sample period / substeps, gravity off in
  the chirp's model, on in the swing's). MuJoCo has no Stribeck curve; the mapping is

      inertia  = armature + mass LEVER^2 + LINK_INERTIA
      damping  = damping                 (viscous)
      coulomb  = frictionloss            (a soft dry-friction constraint, not exact sticking)
      gravity  = mass g LEVER            (m g l)

  and static, stribeck_velocity, offset and gravity_angle have no counterpart (the last two
  are held at their true value, 0). Initial states are the measured ones (sysid does not fit
  them). Its residual is its default: measured - predicted position, per trial divided by
  ||measured|| / sqrt 2.
"""

from __future__ import annotations

import dataclasses
import io
import time
from collections.abc import Mapping, Sequence

import _numpy_reference
import numpy as np

from identify import TrialData
from identify._data import initial_state, noise_scale

FITTED = (
    "inertia", "damping", "coulomb", "static", "stribeck_velocity", "offset", "gravity",
    "gravity_angle",
)  # fmt: skip
_SIGNED = ("offset", "gravity_angle")  # fitted additively (their truth, and start, is 0)
_POSITIVE = ("inertia", "stribeck_velocity")  # divided by: kept above 1e-6 of the start
G = 9.81  # [m/s^2], the MJCF's gravity
LEVER = 0.1  # distance of the link's centre of mass below the hinge [m]
LINK_INERTIA = 1e-5  # the link's own inertia about its centre of mass [kg m^2]
_DIVERGED = 1e8  # residual of a diverged simulation [noise units], as diffsim's


@dataclasses.dataclass(frozen=True)
class EngineFit:
    """One competitor's estimates (diffsim's names and units) and what the fit cost."""

    values: dict[str, float]  # mapped to diffsim's parameters; missing = no counterpart
    initial: list[tuple[float, float]]  # each trial's initial (position, velocity) used
    wall_time: float  # [s]
    evaluations: int  # residual evaluations (simulations of every trial)
    iterations: int
    status: str
    fitted: tuple[str, ...]


def _torque(trial: TrialData) -> np.ndarray:
    return np.zeros(len(trial)) if trial.torque is None else trial.torque


def numpy_positions(
    values: Mapping[str, float], trial: TrialData, substeps: int, initial: tuple[float, float]
) -> np.ndarray:
    """The trial's position [time] simulated by the numpy loop with diffsim's parameters."""
    params = {k: float(values.get(k, 0.0)) for k in _numpy_reference.PARAMETERS}
    if trial.gravity:
        params.update(
            gravity=float(values["gravity"]), gravity_angle=float(values["gravity_angle"])
        )
    out = _numpy_reference.simulate(
        params, 0.0, 0.0, _torque(trial), sample_period=trial.sample_period, substeps=substeps,
        initial_position=initial[0], initial_velocity=initial[1],
    )  # fmt: skip
    return out["position"]


def replay_rmse(
    values: Mapping[str, float], trials: Sequence[TrialData], substeps: int, initial
) -> float:
    """Position RMSE [rad] over every sample of every trial, each simulated whole (single
    shooting, the numpy loop) from its given initial state."""
    errors = [
        numpy_positions(values, t, substeps, x0) - t.position
        for t, x0 in zip(trials, initial, strict=True)
    ]
    return float(np.sqrt(np.mean(np.square(np.concatenate(errors)))))


def fit_scipy(
    trials: Sequence[TrialData],
    start: Mapping[str, float],
    *,
    substeps: int,
    ftol: float = 1e-8,
    xtol: float = 1e-8,
    max_nfev: int | None = None,
) -> EngineFit:
    """`least_squares` with '2-point' Jacobians from `start` (see the module docstring)."""
    from scipy.optimize import least_squares

    started = time.perf_counter()
    measured = [initial_state(t.position, t.sample_period) for t in trials]
    swing = next((i for i, t in enumerate(trials) if t.kind == "free_swing"), None)
    scale = np.array([1.0 if n in _SIGNED else float(start[n]) for n in FITTED])
    x0 = [0.0 if n in _SIGNED else 1.0 for n in FITTED]
    low = [-np.inf if n in _SIGNED else (1e-6 if n in _POSITIVE else 0.0) for n in FITTED]
    if swing is not None:
        x0 += list(measured[swing])
        low += [-np.inf, -np.inf]
    noise = [noise_scale(t.position, t.sample_period) for t in trials]

    def unpack(x):
        values = dict(zip(FITTED, (np.asarray(x[: len(FITTED)]) * scale).tolist(), strict=True))
        initial = list(measured)
        if swing is not None:
            initial[swing] = (float(x[-2]), float(x[-1]))
        return values, initial

    def residuals(x):
        values, initial = unpack(x)
        out = []
        for t, x0_, s in zip(trials, initial, noise, strict=True):
            try:
                r = (numpy_positions(values, t, substeps, x0_) - t.position) / s
            except (OverflowError, ValueError):  # math.sin(inf): the simulation diverged
                r = np.full(len(t), _DIVERGED)
            out.append(np.where(np.isfinite(r), r, _DIVERGED))
        return np.concatenate(out)

    result = least_squares(
        residuals, np.array(x0), jac="2-point", bounds=(np.array(low), np.inf), method="trf",
        x_scale="jac", ftol=ftol, xtol=xtol, max_nfev=max_nfev,
    )  # fmt: skip
    values, initial = unpack(result.x)
    fitted = FITTED + (
        ("swing initial_position", "swing initial_velocity") if swing is not None else ()
    )
    return EngineFit(
        values, initial, time.perf_counter() - started,
        int(result.nfev + result.njev * len(result.x)), int(result.njev), result.message, fitted,
    )  # fmt: skip


def fit_scipy_shooting(
    trials: Sequence[TrialData],
    start: Mapping[str, float],
    *,
    substeps: int,
    segment_ticks: int = 500,
    ftol: float = 1e-8,
    xtol: float = 1e-8,
    max_nfev: int | None = None,
) -> EngineFit:
    """`least_squares` on diffsim's multiple-shooting problem: each trial cut into segments of
    `segment_ticks` ticks, every segment's initial position and velocity fitted (started at the
    Savitzky-Golay states, as diffsim's), continuity gaps weighted as diffsim's (10 / noise
    and 10 min(segment, 0.1 s) / noise). '2-point' differences with `jac_sparsity` (a segment's
    start touches only its rows and one gap), so scipy groups the start columns and a
    Jacobian costs about 12 residual evaluations, not 113; trust-region steps by LSMR."""
    from scipy.optimize import least_squares
    from scipy.optimize._numdiff import group_columns

    from identify._data import local_states

    started = time.perf_counter()
    p = len(FITTED)
    scale = np.array([1.0 if n in _SIGNED else float(start[n]) for n in FITTED])
    x0 = [0.0 if n in _SIGNED else 1.0 for n in FITTED]
    low = [-np.inf if n in _SIGNED else (1e-6 if n in _POSITIVE else 0.0) for n in FITTED]
    layout = []  # per trial: (first column, segment starts, noise)
    for t in trials:
        q, dq = local_states(t.position, t.sample_period)
        firsts = np.arange(0, len(t) - 1, segment_ticks)
        layout.append((len(x0), firsts, noise_scale(t.position, t.sample_period)))
        x0 += [*q[firsts], *dq[firsts]]
    low += [-np.inf] * (len(x0) - p)

    def segments(values, t, x, base, firsts):
        s = len(firsts)
        for k, first in enumerate(firsts):
            last = min(first + segment_ticks, len(t) - 1)
            torque = _torque(t)[first : last + 1]
            piece = dataclasses.replace(t, torque=torque, position=t.position[first : last + 1])
            params = {n: float(values.get(n, 0.0)) for n in _numpy_reference.PARAMETERS}
            if t.gravity:
                params.update(gravity=values["gravity"], gravity_angle=values["gravity_angle"])
            out = _numpy_reference.simulate(
                params, 0.0, 0.0, torque, sample_period=t.sample_period, substeps=substeps,
                initial_position=float(x[base + k]), initial_velocity=float(x[base + s + k]),
            )  # fmt: skip
            yield k, piece, out

    def residuals(x):
        values = dict(zip(FITTED, (np.asarray(x[:p]) * scale).tolist(), strict=True))
        rows = []
        for t, (base, firsts, noise) in zip(trials, layout, strict=True):
            s, duration = len(firsts), segment_ticks * t.sample_period
            errors, gaps = [], []
            try:
                for k, piece, out in segments(values, t, x, base, firsts):
                    q = out["position"]
                    keep = slice(0, None) if k == s - 1 else slice(0, -1)  # shared sample once
                    errors.append((q[keep] - piece.position[keep]) / noise)
                    if k < s - 1:
                        gaps += [
                            (q[-1] - x[base + k + 1]) * 10 / noise,
                            (out["velocity"][-1] - x[base + s + k + 1])
                            * 10 * min(duration, 0.1) / noise,
                        ]  # fmt: skip
                r = np.concatenate(errors + [np.array(gaps)])
            except (OverflowError, ValueError):
                r = np.full(len(t) + 2 * (s - 1), _DIVERGED)
            rows.append(np.where(np.isfinite(r), r, _DIVERGED))
        return np.concatenate(rows)

    sparsity = _shooting_sparsity(trials, layout, p, len(x0), segment_ticks)
    result = least_squares(
        residuals, np.array(x0), jac="2-point", jac_sparsity=sparsity, tr_solver="lsmr",
        bounds=(np.array(low), np.inf), method="trf", x_scale="jac", ftol=ftol, xtol=xtol,
        max_nfev=max_nfev,
    )  # fmt: skip
    values = dict(zip(FITTED, (result.x[:p] * scale).tolist(), strict=True))
    initial = [(float(result.x[b]), float(result.x[b + len(f)])) for b, f, _ in layout]
    groups = int(group_columns(sparsity).max()) + 1  # residual evaluations per Jacobian
    return EngineFit(
        values, initial, time.perf_counter() - started, int(result.nfev + result.njev * groups),
        int(result.njev), result.message, FITTED + ("each segment's initial state",),
    )  # fmt: skip


def _shooting_sparsity(trials, layout, p, n, segment_ticks):
    """Which residual rows each column can move: physical columns all; a segment's start its
    own samples and the gaps on either side of it."""
    import scipy.sparse

    rows = []
    for t, (base, firsts, _) in zip(trials, layout, strict=True):
        s = len(firsts)
        block = np.zeros((len(t) + 2 * (s - 1), n), dtype=bool)
        block[:, :p] = True
        for k, first in enumerate(firsts):
            last = min(first + segment_ticks, len(t) - 1)
            stop = last + 1 if k == s - 1 else last
            for column in (base + k, base + s + k):
                block[first:stop, column] = True
                if k < s - 1:
                    block[len(t) + 2 * k : len(t) + 2 * k + 2, column] = True
                if k > 0:
                    block[len(t) + 2 * (k - 1) : len(t) + 2 * k, column] = True
        rows.append(block)
    return scipy.sparse.csr_matrix(np.concatenate(rows))


# -- mujoco.sysid ------------------------------------------------------------------------------


def mjcf(*, gravity: bool, timestep: float) -> str:
    """A hinge about the y axis with a point-like link `LEVER` below it, driven by a motor."""
    g = G if gravity else 0.0
    return f"""<mujoco model="pendulum">
  <compiler angle="radian"/>
  <option timestep="{timestep!r}" integrator="Euler" gravity="0 0 {-g!r}">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="link">
      <inertial pos="0 0 {-LEVER!r}" mass="1" diaginertia="{LINK_INERTIA!r} {LINK_INERTIA!r} {LINK_INERTIA!r}"/>
      <joint name="hinge" type="hinge" axis="0 1 0" armature="0.01" damping="0" frictionloss="0"/>
    </body>
  </worldbody>
  <actuator><motor name="motor" joint="hinge"/></actuator>
  <sensor><jointpos name="position" joint="hinge"/></sensor>
</mujoco>"""


def _mujoco_parameters(start: Mapping[str, float]):
    """sysid `Parameter`s (armature, damping, frictionloss, mass) from diffsim-named values."""
    from mujoco import sysid

    mass = start["gravity"] / (G * LEVER)
    nominal = {
        "armature": start["inertia"] - mass * LEVER**2 - LINK_INERTIA,
        "damping": start["damping"],
        "frictionloss": start["coulomb"],
        "mass": mass,
    }
    setters = {
        "armature": lambda s, p: setattr(s.joint("hinge"), "armature", p.value[0]),
        # MjsJoint.damping is [linear, two polynomial terms] in MuJoCo 4: only the linear one.
        "damping": lambda s, p: setattr(s.joint("hinge"), "damping", [p.value[0], 0.0, 0.0]),
        "frictionloss": lambda s, p: setattr(s.joint("hinge"), "frictionloss", p.value[0]),
        "mass": lambda s, p: setattr(s.body("link"), "mass", p.value[0]),
    }
    bounds = {"armature": (1e-5, 10.0), "damping": (0.0, 50.0), "frictionloss": (0.0, 50.0),
              "mass": (1e-3, 500.0)}  # fmt: skip
    params = sysid.ParameterDict()
    for name, value in nominal.items():
        params.add(sysid.Parameter(name, value, *bounds[name], modifier=setters[name]))
    return params


def mujoco_values(params) -> dict[str, float]:
    """sysid's fitted values mapped to diffsim's parameters (see the module docstring)."""
    v = {n: float(params[n].value[0]) for n in ("armature", "damping", "frictionloss", "mass")}
    return {
        "inertia": v["armature"] + v["mass"] * LEVER**2 + LINK_INERTIA,
        "damping": v["damping"],
        "coulomb": v["frictionloss"],
        "gravity": v["mass"] * G * LEVER,
    }


def _control(trial: TrialData, substeps: int):
    """The torque held over each tick (zero-order hold), at the MJCF's timestep."""
    from mujoco import sysid

    h = trial.sample_period / substeps
    u = np.repeat(_torque(trial), substeps)
    return sysid.TimeSeries(np.arange(u.size) * h, u[:, None])


def _sequences(trials, substeps, initial):
    import mujoco
    from mujoco import sysid

    out = []
    for t, (q0, v0) in zip(trials, initial, strict=True):
        spec = mujoco.MjSpec.from_string(
            mjcf(gravity=t.gravity, timestep=t.sample_period / substeps)
        )
        model = spec.compile()
        state = sysid.create_initial_state(model, np.array([q0]), np.array([v0]))
        sensor = sysid.TimeSeries.from_names(
            np.arange(len(t)) * t.sample_period, t.position[:, None], model
        )
        out.append(sysid.ModelSequences(t.name, spec, t.name, state, _control(t, substeps), sensor))
    return out


def fit_mujoco(
    trials: Sequence[TrialData], start: Mapping[str, float], *, substeps: int, max_iters: int = 100
) -> tuple[EngineFit, list]:
    """`mujoco.sysid.optimize` from `start` (diffsim-named, mapped); also returns the
    `ModelSequences` (for `mujoco_rmse`)."""
    from mujoco import sysid

    if not hasattr(sysid, "optimize"):  # it hides its own missing extras
        raise ImportError("mujoco.sysid needs mujoco's extras: pip install 'mujoco[sysid]'")
    started = time.perf_counter()
    initial = [initial_state(t.position, t.sample_period) for t in trials]
    sequences = _sequences(trials, substeps, initial)
    params = _mujoco_parameters(start)
    calls = [0]
    residual = sysid.build_residual_fn(models_sequences=sequences)

    def counted(x, p, **kwargs):
        calls[0] += 1 if np.ndim(x) == 1 else np.shape(x)[1]
        return residual(x, p, **kwargs)

    log = io.StringIO()  # its per-iteration printout, kept off the benchmark's table
    fitted, result = sysid.optimize(
        initial_params=params, residual_fn=counted, optimizer="mujoco", verbose=False,
        max_iters=max_iters, output=log,
    )  # fmt: skip
    iterations = len(result.extras.get("objective", ())) if result.extras else -1
    status = (log.getvalue().strip().splitlines() or ["?"])[
        -2 if "total time" in log.getvalue() else -1
    ]
    fit = EngineFit(
        mujoco_values(fitted), initial, time.perf_counter() - started, calls[0], iterations,
        status.split(":")[0].strip(), ("armature", "damping", "frictionloss", "mass"),
    )  # fmt: skip
    return fit, [sequences, fitted]


def mujoco_rmse(trials: Sequence[TrialData], values: Mapping[str, float], substeps: int) -> float:
    """Position RMSE [rad] of the MJCF with diffsim-named `values` (mapped back), each trial
    rolled out whole from its measured initial state."""
    import mujoco
    from mujoco import rollout, sysid
    from mujoco.sysid import apply_param_modifiers

    errors = []
    for t in trials:
        spec = mujoco.MjSpec.from_string(
            mjcf(gravity=t.gravity, timestep=t.sample_period / substeps)
        )
        model = apply_param_modifiers(_mujoco_parameters(values), spec)
        q0, v0 = initial_state(t.position, t.sample_period)
        state0 = sysid.create_initial_state(model, np.array([q0]), np.array([v0]))
        control = np.repeat(_torque(t), substeps)[:, None]
        state, _ = rollout.rollout(model, mujoco.MjData(model), state0, control[:-substeps])
        qpos = np.squeeze(state, 0)[substeps - 1 :: substeps, 1]  # after each tick's substeps
        predicted = np.concatenate([[q0], qpos])[: len(t)]
        errors.append(predicted - t.position)
    return float(np.sqrt(np.mean(np.square(np.concatenate(errors)))))


def relative_errors(values: Mapping[str, float], truth: Mapping[str, float]) -> dict[str, float]:
    """|estimate / truth - 1| per parameter, or |estimate - truth| where the truth is 0 (offset,
    gravity_angle); parameters the engine has no counterpart for are left out."""
    out = {}
    for name, true in truth.items():
        if name in values:
            e = values[name] - true
            out[name] = abs(e / true) if true != 0 else abs(e)
    return out
