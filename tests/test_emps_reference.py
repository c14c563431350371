"""Real data: the EMPS closed loop with the published parameters reproduces the measurement."""

import jax
import numpy as np
import scipy.io

import diffsim as ds

PUBLISHED = dict(inertia=95.1089, damping=203.5034, coulomb=20.3935, offset=-3.1648)


def test_emps_closed_loop_with_published_parameters(emps_mat):
    data = scipy.io.loadmat(emps_mat)
    qm, qg = data["qm"].ravel(), data["qg"].ravel()
    joint = ds.Joint(**PUBLISHED, friction="coulomb", kind="prismatic")
    controller = ds.controllers.Cascade(
        kp=float(data["kp"][0, 0]),
        kv=float(data["kv"][0, 0]),
        drive_gain=float(data["gtau"][0, 0]),
        saturation=10.0,
    )
    inputs = ds.trial_inputs(1e-3, reference=qg, initial_position=qm[0])
    tr = jax.jit(ds.simulate)(joint, controller, inputs)
    relative_error = np.linalg.norm(tr.position - qm) / np.linalg.norm(qm)
    assert relative_error < 1e-3  # the benchmark's document reports 0.0138 %
    # The simulated force follows the recorded one to the inverse model's few percent.
    force = data["vir"].ravel() * float(data["gtau"][0, 0])
    assert np.linalg.norm(tr.command - force) / np.linalg.norm(force) < 0.1
