"""The application layer: what a user runs around the models.

* :mod:`.scoring`: evaluate a fitted model on a trace (NN error, map ATE), training overlap;
* :mod:`.records`: the typed records written to and read from JSON (fit summary, evaluation,
  experiment results);
* :mod:`.run_folder`, :mod:`.outputs`: a run folder, what ``wifislam fit`` writes into it,
  checkpoints, signal maps;
* :mod:`.figures`, :mod:`.report`: the figures and the self-contained HTML report;
* :mod:`.experiment`: the paper's experiment (``wifislam reproduce``).

Dependencies point one way: ``data -> models -> evaluation (metrics) -> workflow -> cli``.
"""
