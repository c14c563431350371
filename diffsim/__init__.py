"""diffsim: a differentiable JAX simulator of actuator and leg dynamics.

The package never changes global JAX settings: enable float64 yourself
(`jax.config.update("jax_enable_x64", True)`) for identification; the CLI does.

Names are loaded on first use (PEP 562), so `import diffsim` and the CLI's file commands
(`import`, `inspect`, `export`) do not pay for importing JAX.
"""

from ._lazy import lazy_exports

_EXPORTS = {
    "InputError": "._errors",
    "SimulationError": "._errors",
    "Channel": "._recording",
    "Recording": "._recording",
    "Trial": "._recording",
    "read_recording": "._mcap",
    "write_recording": "._mcap",
    "import_log": "._importers",
    "Drive": "._joint",
    "HardStops": "._joint",
    "Joint": "._joint",
    "replace": "._joint",
    "JointState": "._integrator",
    "substep": "._integrator",
    "Sensor": "._sensor",
    "Trajectory": "._simulate",
    "TrialInputs": "._simulate",
    "simulate": "._simulate",
    "simulate_cost": "._simulate",
    "loop_unroll": "._simulate",
    "Tick": "._simulate",
    "trial_inputs": "._simulate",
    "Model": ".documents.model",
    "controller_from_spec": ".documents.model",
    "controller_spec": ".documents.model",
    "joint_from_parameters": ".documents.model",
    "joint_parameters": ".documents.model",
    "load_model": ".documents.model",
    "model_document": ".documents.model",
    "parse_model": ".documents.model",
    "controller_from_trial": "._trials",
    "free_swing": "._trials",
    "inputs_from_trial": "._trials",
    "position_chirp": "._trials",
    "sine": "._trials",
    "step": "._trials",
    "torque_chirp": "._trials",
    "synthetic_recording": "._synthetic",
    "replay_recording": "._synthetic",
    "replay_trial": "._synthetic",
    "simulate_batch": "._batch",
    "batch_mesh": "._batch",
    "controllers": ".controllers",
    "export": ".export",
    "friction": ".friction",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS, globals())


def __dir__():
    return __all__
