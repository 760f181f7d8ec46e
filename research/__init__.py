"""Research on the engine: benchmarks, the reconstruction bench and its truth models, the
seed's experiments, and the figures of merit and baselines they compare against.

Above ``probing/`` (it imports the engine, never the other way), below ``cli/``
(``fluxprobe bench`` and ``fluxprobe experiment``). Nothing a probing job runs lives here.
"""
