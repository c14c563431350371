"""Least squares: the output-error problem, multiple shooting, Levenberg-Marquardt,
multi-start, the covariance of the estimate and the block bootstrap."""
