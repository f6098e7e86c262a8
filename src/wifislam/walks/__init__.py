"""Phone walks: dead reckoning, matching walks by WiFi and placing them in one frame.

The layer between the data (:mod:`wifislam.data`: traces and inertial streams) and the models
(:mod:`wifislam.models`): numpy and scipy only, no estimator. Every model of many phone walks
(the DGLVM's odometry prior, the ``graphslam`` pose graph) starts from what it computes.

* :mod:`.pdr`: pedestrian dead reckoning, steps and headings from the inertial streams;
* :mod:`.odometry`: :class:`~.odometry.Odometry`, each scan's displacement from the previous scan
  of its walk, with the prior scales shared by the walk models;
* :mod:`.similarity`: the levelled weighted-Jaccard similarity of scans;
* :mod:`.closures`: WiFi loop closures (mutual nearest neighbours) and the walk groups they join;
* :mod:`.vote`: a walk's PDR track placed onto others by a kernel vote over its matches;
* :mod:`.pairs`: every walk pair's relative pose by that vote, and their maximum spanning tree;
* :mod:`.path_loss`: walks moved rigidly so that one log-distance path-loss model explains
  every reading;
* :mod:`.placement`: the starting map of a phone fit (the steps above in order);
* :mod:`.steps`: what a placement has done so far, kept so that an interrupted one resumes;
* :mod:`.factors`: the graph's factors (priors, odometry edges, robust closures) with their noise
  models and sparse Jacobians;
* :mod:`.pose_graph`: the per-scan relaxation of the walks (the graph's second stage);
* :mod:`.graph`: the walk graph (walk poses, closures, anchors, priors) by least squares;
* :mod:`.tracks`: a walk's track fitted to positions (new walks on a fitted map).
"""
