"""The crashes the mutation property test (tests/test_document_mutations.py, slow) found in
its full run, each refused at the schema layer as one `InputError` naming the field: fast
regressions of what the report used to hit as a KeyError or a format error."""

from __future__ import annotations

import copy

import pytest

from diffsim._errors import InputError
from diffsim.documents.gains import check_gains
from diffsim.documents.model import check_report_document

from .test_report import model_document

GAINS = {
    "version": 1,
    "sample_rate": 1000.0,
    "gains": {"kp": {"value": 20.0}},
    "baseline": {"kp": {"value": 10.0}},
    "performance": {"cost": 0.0035, "rmse": 0.0035, "undefined": None},
    "baseline_performance": {"cost": 0.0051, "rmse": 0.0051},
}


@pytest.mark.parametrize(
    "key", ["walkers", "steps", "burn_in", "thin", "samples", "acceptance_fraction",
            "steps_per_autocorrelation_time", "likelihood"],
)  # fmt: skip
def test_an_mcmc_account_without_what_the_report_prints_is_refused(key):
    document = model_document()
    check_report_document(document)  # the whole account passes
    del document["mcmc"][key]  # found: "delete ['mcmc', 'walkers']" -> KeyError in the report
    with pytest.raises(InputError, match=rf"^mcmc\.{key}: missing"):
        check_report_document(document)


@pytest.mark.parametrize("value", ["text", [1, 2], {"a": 1}, True])
def test_a_mcmc_count_of_the_wrong_type_is_refused(value):
    document = model_document()
    document["mcmc"]["walkers"] = value
    with pytest.raises(InputError, match=r"^mcmc\.walkers: expected a number"):
        check_report_document(document)


@pytest.mark.parametrize("section", ["performance", "baseline_performance"])
@pytest.mark.parametrize("value", ["text", [1, 2], {"a": 1}, True])
def test_a_performance_that_is_not_a_number_is_refused(section, value):
    gains = copy.deepcopy(GAINS)
    check_gains(gains)  # numbers, and null for an undefined metric, pass
    gains[section]["cost"] = value  # found: "replace ['baseline_performance', 'cost']"
    with pytest.raises(InputError, match=rf"^{section}\.cost: expected a number"):
        check_gains(gains)


@pytest.mark.parametrize("value", [None, "text", [1, 2], 5, {"verdict": 5}])
def test_an_adequacy_that_is_not_an_object_with_a_text_verdict_is_refused(value):
    document = model_document()
    document["adequacy"] = {"verdict": "adequate"}
    check_report_document(document)
    document["adequacy"] = value  # found: "replace ['adequacy']" (None) -> AttributeError
    with pytest.raises(InputError, match=r"^adequacy(\.verdict)?: expected"):
        check_report_document(document)


@pytest.mark.parametrize("key", ["aic", "bic", "parameters"])
def test_a_selection_criterion_without_what_the_table_prints_is_refused(key):
    document = model_document()
    document["criteria"] = {
        "viscous": {"aic": 10.0, "bic": 12.0, "parameters": 2, "residuals": 500},
        "coulomb": {"aic": 8.0, "bic": 11.0, "parameters": 3, "residuals": 500},
    }
    check_report_document(document)
    # found: "delete ['criteria', 'viscous', 'parameters']" -> KeyError in the selection table
    del document["criteria"]["viscous"][key]
    with pytest.raises(InputError, match=rf"^criteria\.viscous\.{key}: missing"):
        check_report_document(document)
    document["criteria"]["viscous"][key] = 2.5
    if key == "parameters":
        with pytest.raises(InputError, match=r"^criteria\.viscous\.parameters: expected a whole"):
            check_report_document(document)
