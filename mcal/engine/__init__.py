"""Vectorised, chunked Monte Carlo over calibrations (uses :mod:`mcal.physics`)."""
