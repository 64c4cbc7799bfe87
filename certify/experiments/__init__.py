"""The paper's experiments, each reproducible on its own (``ratnn reproduce NAME``).

Every experiment is a module of this package with a ``run(out: Path, quick: bool) ->
list[Row]`` function: it writes its figures into ``out`` and returns one
:class:`~certify.experiments.report.Row` per number or figure of the paper it reproduces.
``quick=True`` is the setting of ``make demo`` (minutes on two cores); the full setting is
what the docs' results table reports.
"""

from __future__ import annotations

from certify.experiments.report import Row

__all__ = ["EXPERIMENTS", "Row"]

# name -> (module, one-line description); one line per experiment, in the paper's order.
EXPERIMENTS: dict[str, tuple[str, str]] = {
    "activations": ("certify.experiments.activations",
                    "Rtanh, Rsig, IReLU against tanh, sigmoid, ReLU; sector constraints"),
    "output_bound": ("certify.experiments.output_bound",
                     "certified output range of an Rtanh network (export + SOS)"),
    "reach": ("certify.experiments.reach", "reachable sets, tanh vs Rtanh pendulum, Reach-LP"),
    "roa": ("certify.experiments.roa", "regions of attraction, tanh vs Rtanh (Fig. ROA*)"),
    "published": ("certify.experiments.published", "Yin et al.'s published loop: our ROA vs "
                  "their QC ellipsoid"),
    "synthesis": ("certify.experiments.synthesis", "controller synthesis, sound vs the paper's "
                  "programs (Figs. OneDSymsStates, 3DSymsStates, IPrationalSymsStates)"),
}
