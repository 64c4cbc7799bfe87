"""One row of the reproduction report: a result of the paper beside ours."""

from __future__ import annotations

from dataclasses import dataclass

STATUSES = ("validated", "not certified", "no certificate", "failed")


@dataclass(frozen=True)
class Row:
    """A result of the paper and ours.

    ``status``: ``"validated"`` only when every certificate behind ``ours`` passed the
    independent check; ``"not certified"`` when a certificate was sought and refused (say
    why in ``note``); ``"no certificate"`` for results that are not proofs (figures of
    activations, sampled quantities); ``"failed"`` when the experiment raised.
    """

    experiment: str
    result: str  # what is measured, e.g. "region of attraction area, Rtanh controller"
    paper: str  # the paper's value or figure, e.g. "58" or "Fig. ROARationalAF"
    ours: str
    status: str
    runtime_s: float
    figure: str | None = None  # file name inside the output folder
    note: str = ""

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"Row.status must be one of {STATUSES}, got {self.status!r}")
