"""Intrinsic point descriptors from a Laplacian eigenbasis."""

from __future__ import annotations

import numpy as np


def wave_kernel_signature(evals: np.ndarray, evecs: np.ndarray, n_energies: int = 64,
                          variance: float = 6.0) -> np.ndarray:
    """Wave kernel signature (Aubry et al. 2011), (n, n_energies), each column unit-normalised.

    Log-energies are spread evenly over the spectrum actually computed, and the Gaussian band
    width is ``variance`` energy steps, as in the original paper.
    """
    lam = np.maximum(evals[1:], 1e-12)  # the constant eigenfunction carries nothing
    phi2 = evecs[:, 1:] ** 2
    log_l = np.log(lam)
    e = np.linspace(log_l[0], log_l[-1] / 1.02, n_energies)
    sigma = variance * (e[1] - e[0])
    weights = np.exp(-((e[:, None] - log_l[None, :]) ** 2) / (2.0 * sigma**2))  # (E, k)
    wks = phi2 @ weights.T / weights.sum(1)[None, :]
    return wks / np.maximum(np.linalg.norm(wks, axis=0, keepdims=True), 1e-12)
