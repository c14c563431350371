"""MODEL.json with a posterior: each parameter's posterior summary beside its least-squares
values, and a top-level "mcmc" key with the chain's diagnostics, the priors, the noise scales
and the posterior-predictive bands. The samples themselves go to MODEL.posterior.npz
(`diffsim.documents.posterior`): `samples` [n, p] in SI units and their `names` [p] (free
parameters, then `noise_std.TRIAL`), the nuisance samples, and a thinned per-walker `trace`
[steps, walkers, p] for trace plots.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from . import _priors
from ._posterior import Posterior
from ._start import NUISANCE


def posterior_document(
    document: dict[str, Any], posterior: Posterior, *, samples_file: str | os.PathLike
) -> dict[str, Any]:
    """MODEL.json with the posterior beside the least-squares values, and the "mcmc" key."""
    document = dict(document)
    parameters = {n: dict(e) for n, e in document["parameters"].items()}
    summary = posterior.summary()
    for name, stats in summary.items():
        if name in parameters:
            parameters[name]["posterior"] = stats
    document["parameters"] = parameters
    diagnostics = posterior.chain.diagnostics(posterior.coordinates)
    held = posterior.held_nuisance
    diagnostics["nuisance"] = {
        "sampled": "sampled",
        "profiled": "profiled (linearised least-squares re-solve for each parameter set)",
        "held": "held at least squares",
    }[posterior.nuisance]
    diagnostics["likelihood_adjusted"] = posterior.adjusted
    if posterior.nuisance == "held":
        diagnostics["warnings"].append(
            f"the {held} nuisance terms (multiple-shooting segment start states, sensor "
            "offsets) are held at their least-squares values: the intervals are conditional "
            "on them, so somewhat narrow"
        )
    # Report tau and ESS of the physical parameters and noise scales, not of the nuisance.
    physical = [i for i, c in enumerate(posterior.coordinates) if not c.startswith(NUISANCE)]
    for key, values in (
        ("autocorrelation_time", posterior.chain.tau),
        ("effective_sample_size", posterior.chain.ess),
    ):
        diagnostics[key] = {
            n: float(values[i]) for n, i in zip(posterior.names, physical, strict=True)
        }
    noise = [n for n in posterior.names if n.startswith(_priors.NOISE_PREFIX)]
    diagnostics.update(
        {
            "likelihood": posterior.likelihood.as_dict(),
            "priors": {n: posterior.priors[n].as_dict() for n in posterior.names},
            "noise_std": {n.removeprefix(_priors.NOISE_PREFIX): summary[n] for n in noise},
            "min_effective_sample_size": float(np.min(posterior.chain.ess[physical])),
            "samples_file": Path(samples_file).name,
            "predictive": posterior.predictive,
        }
    )
    document["mcmc"] = diagnostics
    return document
