"""Numpy oracles: the readable, formula-by-formula versions of the compiled kernels, the tests' ground truth."""
