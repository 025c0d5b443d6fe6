"""The estimator with its uncertainty: what `windcomp process` and the live wind node both run.

``estimate_streams(streams, inst, sigmas)`` aligns, estimates and fills the covariance columns of
the ``air`` dict (var_u, var_v, var_w, cov_uv, cov_uw, cov_vw in ENU; var_ua_x.. in body FRD) by the
first-order propagation of the input uncertainties (wind_node.physics.covariance), so a
published wind always carries its uncertainty. One code path for one sample and for a flight.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wind_node.physics import estimator
from wind_node.physics.covariance import (
    InputSigmas,
    covariance_elements,
    covariance_elements_fast,
    rate_error_covariance,
)

if TYPE_CHECKING:
    import numpy as np

    from wind_node.physics.installation import Installation

_PAIRS = {
    "var_u": (0, 0),
    "var_v": (1, 1),
    "var_w": (2, 2),
    "cov_uv": (0, 1),
    "cov_uw": (0, 2),
    "cov_vw": (1, 2),
}
# the air columns add_covariance fills
COVARIANCE_KEYS = (*_PAIRS, "var_ua_x", "var_ua_y", "var_ua_z", "cov_ua_xy", "cov_ua_xz", "cov_ua_yz")


def add_covariance(
    aligned: dict[str, np.ndarray], air: dict[str, np.ndarray], inst: Installation, sigmas: InputSigmas
) -> dict[str, np.ndarray]:
    """Fill the covariance columns of ``air`` in place (m^2/s^2) and return it (many samples: the
    closed-form sum ``covariance_elements_fast``, equal to the reference to rounding)."""
    n = len(air["t"])
    if not any(inst.lever_arm):
        # the rates enter only through omega x L: with no lever arm a source without body rates
        # (NaN, unknown) gives the same covariance as any rates (0 * finite terms are exact zeros)
        zero = np.zeros(np.shape(aligned["p"]))
        aligned = {**aligned, "p": zero, "q": zero, "r": zero}
    cw, ca = (covariance_elements if n == 1 else covariance_elements_fast)(aligned, air, inst, sigmas)
    for key, ij in _PAIRS.items():
        air[key] = cw[ij]
    if sigmas.rates_from_attitude_step_s > 0.0 and any(inst.lever_arm):
        att = (np.asarray(aligned[k], dtype=float) for k in ("roll", "pitch", "heading"))
        for key, add in zip(_PAIRS, rate_error_covariance(sigmas, inst.lever_arm, *att)):
            air[key] = air[key] + add
    # air velocity comes back in FLU; the air columns are FRD: flip y and z (variances unchanged)
    air["var_ua_x"], air["var_ua_y"], air["var_ua_z"] = ca[0, 0], ca[1, 1], ca[2, 2]
    air["cov_ua_xy"], air["cov_ua_xz"], air["cov_ua_yz"] = -ca[0, 1], -ca[0, 2], ca[1, 2]
    return air


def estimate_streams(
    streams: dict[str, dict[str, np.ndarray]],
    inst: Installation,
    sigmas: InputSigmas | None = InputSigmas(),
    backend: str = "auto",
) -> dict[str, np.ndarray]:
    """Air data and wind at every probe sample, with covariance unless ``sigmas`` is None
    (``backend``: the estimator's, see ``estimator.estimate_aligned``)."""
    return with_covariance(*estimate_inputs(streams, inst, backend), inst, sigmas)


def estimate_inputs(
    streams: dict[str, dict[str, np.ndarray]], inst: Installation, backend: str = "auto"
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``estimate_streams``'s first part: (the aligned inputs, the air columns without the
    covariance), for a caller that computes the covariance elsewhere (``with_covariance``)."""
    aligned = estimator.align(streams, inst)
    return aligned, estimator.estimate_aligned(aligned, inst, backend=backend)


def with_covariance(
    aligned: dict[str, np.ndarray],
    air: dict[str, np.ndarray],
    inst: Installation,
    sigmas: InputSigmas | None = InputSigmas(),
) -> dict[str, np.ndarray]:
    """``estimate_streams``'s second part: ``air`` with its covariance columns unless
    ``sigmas`` is None (in place; returned)."""
    if sigmas is not None and len(air["t"]):
        add_covariance(aligned, air, inst, sigmas)
    return air
