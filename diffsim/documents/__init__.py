"""The document formats, one module each: their versions, reading, writing and checks.

- `model`: MODEL.json (`VERSION`, `parse_model`, `load_model`, `model_document`);
  identify builds it from a fit (`identify.result_document`).
- `gains`: GAINS.json (`VERSION`, `read_gains`, `check_gains`); tune builds it
  (`tune.gains_document`).
- `posterior`: MODEL.posterior.npz (`samples_path`, `write_samples`, `read_samples`,
  `load_posterior`); identify's MCMC fills it.

Every reader raises `InputError` naming the file and what is wrong. The JSON documents are
written by `diffsim._files.write_json` (atomic, an existing file only with `force`).
"""
