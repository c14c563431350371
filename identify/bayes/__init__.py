"""The posterior: priors, the log posterior, ensemble MCMC, the posterior predictive."""
