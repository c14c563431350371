"""identify: fit a joint's inertia, friction and gravity terms to recorded trials.

One entry function, `identify(trials, friction=...)`, and `result_document(result)` for the
MODEL.json that `diffsim simulate` and `diffsim.load_model` read. The methods are public too:
equation error (IDIM-LS), frequency response of chirps, output error by Levenberg-Marquardt.
Run with float64 enabled; the package never changes JAX settings itself.
"""

from ._data import TrialData as TrialData
from ._data import trial_data as trial_data
from ._document import result_document as result_document
from ._equation_error import EquationErrorResult as EquationErrorResult
from ._equation_error import equation_error as equation_error
from ._equation_error import filtered_states as filtered_states
from ._frequency_response import FirstOrderFit as FirstOrderFit
from ._frequency_response import FrequencyResponse as FrequencyResponse
from ._frequency_response import fit_first_order as fit_first_order
from ._frequency_response import frequency_response as frequency_response
from ._identify import MODELS as MODELS
from ._identify import IdentifyResult as IdentifyResult
from ._identify import ModelFit as ModelFit
from ._identify import identify as identify
from ._metrics import fit_metrics as fit_metrics
from ._metrics import fit_percent as fit_percent
from ._metrics import ljung_box as ljung_box
from ._options import FitOptions as FitOptions
from ._posterior import Posterior as Posterior
from ._posterior import posterior_document as posterior_document
from ._posterior import sample_posterior as sample_posterior
from ._posterior import samples_path as samples_path
from ._posterior import write_samples as write_samples
from ._selection import information_criteria as information_criteria


def __getattr__(name: str):
    # The report pulls in matplotlib and Jinja2 (a third of a second): only when asked for,
    # so `diffsim identify` does not pay for it.
    if name == "model_report":
        from ._report import model_report

        return model_report
    raise AttributeError(f"module 'identify' has no attribute {name!r}")
