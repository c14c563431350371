"""Initial estimates: equation error (inverse model on filtered derivatives) and the
frequency response of chirps. Linear in the parameters, fast, and the start of the output-error
fit."""
