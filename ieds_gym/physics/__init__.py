"""Physics of the integrated electric drive system: numpy and numba only, no Gymnasium."""
