"""identify: fit a joint's inertia, friction and gravity terms to recorded trials.

One entry function, `identify(trials, friction=...)`, and `result_document(result)` for the
MODEL.json that `diffsim simulate` and `diffsim.load_model` read. The methods are public too:
equation error (IDIM-LS), frequency response of chirps, output error by Levenberg-Marquardt.
Run with float64 enabled; the package never changes JAX settings itself.

Names are loaded on first use (PEP 562), so `diffsim --help` and the CLI's subcommand
modules (`identify._cli`) do not pay for importing JAX.
"""

from diffsim._lazy import lazy_exports

_EXPORTS = {
    "TrialData": "._data",
    "trial_data": "._data",
    "result_document": "._document",
    "EquationErrorResult": ".initial._equation_error",
    "equation_error": ".initial._equation_error",
    "filtered_states": ".initial._equation_error",
    "FirstOrderFit": ".initial._frequency_response",
    "FrequencyResponse": ".initial._frequency_response",
    "fit_first_order": ".initial._frequency_response",
    "frequency_response": ".initial._frequency_response",
    "MODELS": "._identify",
    "IdentifyResult": "._identify",
    "ModelFit": "._identify",
    "identify": "._identify",
    "FitOptions": "._options",
    "fit_metrics": "._metrics",
    "fit_percent": "._metrics",
    "ljung_box": "._metrics",
    "Posterior": ".bayes._posterior",
    "SamplerOptions": ".bayes._options",
    "posterior_document": ".bayes._document",
    "sample_posterior": ".bayes._posterior",
    "samples_path": "diffsim.documents.posterior",
    "write_samples": "diffsim.documents.posterior",
    "information_criteria": "._selection",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_exports(__name__, _EXPORTS, globals())


def __dir__():
    return __all__
