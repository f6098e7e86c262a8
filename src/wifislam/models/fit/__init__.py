"""The solvers: what optimises a :class:`wifislam.models.gp.Objective`, apart from the models.

* :mod:`.lbfgs`: full-batch L-BFGS on the collapsed bound (:func:`.lbfgs.minimize`, with jitter
  recovery) and the two-stage schedule of the GP models (:func:`.lbfgs.fit_in_stages`: the noise
  variance held at its initial value first, as the vargplvm demos do, then free);
* :mod:`.svi`: stochastic variational fitting on minibatches of walk stretches with an explicit
  q(U) (:func:`.svi.fit_svi`);
* :mod:`.records`: what a fit did (:class:`.records.FitResult`) and where an unfinished one stands
  (:class:`.records.FitProgress`), plain numpy records;
* :mod:`._malloc`: glibc's malloc settings during fits.

The estimators (:mod:`wifislam.models.dglvm`, :mod:`wifislam.models.map_gplvm`) build the
objective and its data and hand them here; a solver knows nothing of an estimator. Nothing is
imported here, so that :mod:`.records` stays cheap (no JAX).
"""
