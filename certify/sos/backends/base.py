"""What every back end returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Raw:
    """``status`` in :data:`certify.sos.solution.STATUSES`; ``solver_status`` the solver's own
    word; ``x`` the decision values in the conic's variable order (or None)."""

    status: str
    solver_status: str
    x: np.ndarray | None
    seconds: float
    z: np.ndarray | None = None  # the last dual iterate of the conic, where the solver gives one
    gram_trace: float | None = None  # Σ_k tr(Z_k) of the PSD cones' duals, where given
    # (how fast the optimum moves as every Gram block is shifted: certify.sos.boundary.shift)
