"""The seed's simulations (G.1–G.4) as pure computations returning tables and arrays.

Each module has a ``Config`` (``quick()``, ``medium()``, ``full()``) and ``run(config)``
returning an :class:`~research.experiments.common.ExperimentResult`; the CLI
(``fluxprobe experiment NAME``) writes the table as JSON and draws the plots.

==============  ==========================================  ============================
name            seed                                         module
==============  ==========================================  ============================
pulse-train     G.1, Figure 4 (third panel)                  :mod:`.pulse_train`
dead-time       G.2, Figure 24                               :mod:`.dead_time`
normality       G.4, Figure 29                               :mod:`.normality`
nlos            G.3, Figure 25                               :mod:`.nlos`
e23             E.2.3, Figure 9 (against a TCSPC histogram)  :mod:`.e23`
==============  ==========================================  ============================
"""

from .common import EXPERIMENTS, ExperimentResult, get_experiment

__all__ = ["EXPERIMENTS", "ExperimentResult", "get_experiment"]
