"""The application layer: what a user runs around the models.

* :mod:`.evaluate`: evaluate a fitted model on a trace, the ``evaluation.json`` record (the
  scores are :mod:`wifislam.evaluation`);
* :mod:`.records`: the typed records written to and read from JSON (fit summary, evaluation,
  experiment results);
* :mod:`.run_folder`, :mod:`.outputs`: a run folder, what ``wifislam fit`` writes into it,
  checkpoints, signal maps;
* :mod:`.figures`, :mod:`.report`: the figures and the self-contained HTML report;
* :mod:`.experiment`: the paper's experiment (``wifislam reproduce``).

Dependencies point one way: ``data -> models -> evaluation (scores) -> workflow -> cli``.
"""
