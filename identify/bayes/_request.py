"""The posterior of a MODEL.json about to be written: what is asked for, checked before any
fitting starts (`mcmc_request`), then sampled and written beside it (`sample_for_model`)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from diffsim import InputError
from diffsim._files import check_writable
from diffsim.documents.posterior import samples_path, write_samples

from . import _mcmc, _priors
from ._document import posterior_document
from ._options import SamplerOptions
from ._posterior import Posterior, sample_posterior


def checkpoint_path(model_path: str | os.PathLike) -> Path:
    """MODEL.json -> MODEL.mcmc-checkpoint.npz (beside it)."""
    path = Path(model_path)
    return path.with_name(path.stem + ".mcmc-checkpoint.npz")


@dataclasses.dataclass(frozen=True)
class McmcRequest:
    """A posterior asked for beside MODEL.json, its files and options checked."""

    output: Path  # MODEL.json
    options: SamplerOptions
    priors: Path | None
    resume: bool
    force: bool

    @property
    def samples(self) -> Path:
        return samples_path(self.output)

    @property
    def checkpoint(self) -> Path:
        return checkpoint_path(self.output)


def mcmc_request(
    output: str | os.PathLike,
    *,
    options: SamplerOptions | None = None,
    priors: str | os.PathLike | None = None,
    resume: bool = False,
    force: bool = False,
) -> McmcRequest:
    """Check the priors file and the files a posterior of `output` reads and writes
    (`InputError` naming the parameter); nothing is written."""
    request = McmcRequest(
        Path(output),
        options or SamplerOptions(),
        None if priors is None else Path(priors),
        bool(resume),
        bool(force),
    )
    if request.priors is not None:
        _priors.read_priors(request.priors)  # a bad file fails now, not after the fit
    if request.resume and not request.checkpoint.exists():
        raise InputError(
            "resume: no checkpoint to continue", path=request.checkpoint, parameter="resume"
        )
    if not request.resume and not force and request.checkpoint.exists():
        raise InputError(
            "exists: a chain of an earlier run; pass resume to continue it or force to start "
            "anew (replacing it)",
            path=request.checkpoint,
            parameter=("resume", "force"),
        )
    # The samples are renamed into place before MODEL.json (`diffsim._files.output_set`):
    # without MODEL.json they are the half of a set a killed run left, which resume redoes.
    check_writable(request.samples, force=force or (request.resume and not request.output.exists()))
    return request


def sample_for_model(
    result,
    document: dict[str, Any],
    request: McmcRequest,
    *,
    progress: Callable[[_mcmc.ChainProgress], None] | None = None,
    say: Callable[[str], None] | None = None,
) -> tuple[dict[str, Any], Posterior]:
    """Sample the chosen model's posterior, write the samples `.npz` beside MODEL.json, and
    return MODEL.json's document with the posterior in it."""
    posterior = sample_posterior(
        result.chosen,
        options=request.options,
        priors=request.priors,
        checkpoint=request.checkpoint,
        resume=request.resume,
        progress=progress,
        say=say,
    )
    write_samples(
        request.samples,
        posterior,
        force=request.force or (request.resume and not request.output.exists()),
    )
    return posterior_document(document, posterior, samples_file=request.samples), posterior
