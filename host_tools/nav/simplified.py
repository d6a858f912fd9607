"""The simplified model: the paper's error equations (rins-model.md section 5).

    phi_dot = -C_p^n dw          (eq. 7; vehicle at rest, earth rate and noise neglected)
    dv_dot  =  f^n x phi + C_p^n df      (eq. 10; f^n = (0, 0, g))
    dp_dot  =  dv                (eq. 12)

driven by the constant errors of ``--errors`` along the gimbal angles that the device
reported (``error_forcing``, without the earth rate). No Schuler feedback and no earth
rate coupling: over hours it departs from the linear model, and that difference is a
result (the summary states it). The vertical channel is held as in the other models.
"""

from __future__ import annotations

from host_tools.nav.error_dynamics import simplified_system_matrix
from host_tools.nav.linear import ErrorModel


def simplified_model(first, rate_hz: float, output_every: int, errors) -> ErrorModel:
    """The paper's model (see the module docstring)."""
    A = simplified_system_matrix(errors.site.latitude_rad, errors.site.height_m)
    return ErrorModel("simplified", A, False, first, rate_hz, output_every, errors,
                      notes=["initial errors zero; earth rate and Schuler feedback neglected "
                             "(rins-model.md section 5)"])
