"""The models: label-free latent-variable WiFi-SLAM and the labelled fingerprinting references.

Estimators (scikit-learn's contract, :mod:`.base`): :class:`~.dglvm.DGLVM`,
:class:`~.bgplvm.BayesianGPLVM`, :class:`~.map_gplvm.GPLVMWiFiSLAM`, :class:`~.isomap.IsomapSLAM`
(all :class:`~.base.LatentModel`, fitted on a :class:`~wifislam.data.ScanTrace`) and
:class:`~.fingerprinting.KNNFingerprinting`, :class:`~.fingerprinting.GPRegressionFingerprinting`
(fitted on signal and position arrays). :mod:`.registry` lists them; :mod:`.gp_base` holds what
the two GP models share, :mod:`.dglvm_odometry` the DGLVM's odometry fit, :mod:`.constants` their
numerical constants. Below the estimators, :mod:`.gp` holds the GP mathematics (:mod:`.gp.kernels`,
:mod:`.gp.bound`, :mod:`.gp.uncollapsed`, :mod:`.gp.not_heard`, :mod:`.gp.priors`,
:mod:`.gp.diversity`, :mod:`.gp.predictive`, :mod:`.gp.map_objective`) and the DGLVM's objective
as a composition of typed terms; :mod:`.fit` the solvers that optimise it (:mod:`.fit.lbfgs`,
:mod:`.fit.svi`). The other building blocks are :mod:`.odometry` (the odometry prior),
:mod:`.back_constraints`, :mod:`.inference` (test-time inference), :mod:`.init` and
:mod:`.transforms`; :mod:`.neighbours` is the nearest-neighbour search of localization;
:mod:`.persistence` saves and loads fitted models.

Equations are cited with the paper they come from: "DGLVM paper eq. 13" (*A Diversified
Generative Latent Variable Model for WiFi-SLAM*, AAAI, the paper the package implements; "the
DGLVM paper's section 5" likewise), "Titsias & Lawrence 2010 eq. 14" (the Bayesian GPLVM), and
Ferris, Fox and Lawrence (2007) for GPLVM WiFi-SLAM.

Nothing is imported here: ``wifislam.models.registry`` must stay cheap (no JAX, no scikit-learn).
"""
