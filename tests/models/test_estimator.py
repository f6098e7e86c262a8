"""The scikit-learn estimator contract of every registered model (wifislam.models.base).

scikit-learn's own checks run where they apply: the ones that only construct, clone, inspect and
set parameters (``_SKLEARN_CHECKS`` below, for all six registered models).

The rest of ``check_estimator`` cannot apply, for these reasons:

* the latent models (dglvm, bgplvm, gplvm, isomap) are unsupervised and their ``fit`` takes a
  :class:`~wifislam.data.ScanTrace` (signals with times, walks and AP ids), not an array ``X``
  and a target ``y``; every check that calls ``fit(X, y)`` on generated arrays (fit returns self,
  idempotence, pickling, overwritten or added parameters, ``n_features_in_``, dtypes, NaN/inf,
  sparse input, sample order and subset invariance, empty data...) fails at the call. Those that
  make sense for a trace are re-implemented here on a small synthetic trace (the ``*_on_a_trace``
  tests). They have no ``predict``/``transform(X)``/``score`` on arrays either (``transform`` and
  ``localize`` take a trace), so the transformer/regressor/clusterer checks do not apply;
  ``check_estimators_unfitted`` passes only vacuously (it looks for ``predict``).
* the labelled fingerprinting references (knn, gpr) do take arrays, but their target is an
  (n, 2) array of positions: scikit-learn's generic checks pass a 1-D ``y`` (or none), which
  they refuse with a :class:`~wifislam.errors.WifiSlamError`; and NaN/inf is refused with a
  ``WifiSlamError``, not with scikit-learn's exact ``ValueError`` messages.
* ``check_estimators_unfitted`` needs ``sklearn.exceptions.NotFittedError`` itself; the package's
  :class:`~wifislam.errors.NotFittedError` is a ``WifiSlamError``, ``ValueError`` and
  ``AttributeError`` but not scikit-learn's class (``wifislam.errors`` must not import
  scikit-learn, see its docstring). ``sklearn.utils.validation.check_is_fitted`` does work on
  every model (``__sklearn_is_fitted__``), tested below.
* ``check_param_validation`` needs ``_parameter_constraints``: settings are validated by ``fit``
  with the package's own messages instead.
"""

import inspect
import json
import pickle
import subprocess
import sys

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError as SklearnNotFittedError
from sklearn.utils import estimator_checks
from sklearn.utils.validation import check_is_fitted

from wifislam.data import Preprocessing, ScanTrace
from wifislam.errors import NotFittedError, WifiSlamError
from wifislam.models.base import LatentModel
from wifislam.models.bgplvm import BayesianGPLVM
from wifislam.models.dglvm import DGLVM
from wifislam.models.isomap import IsomapSLAM
from wifislam.models.map_gplvm import GPLVMWiFiSLAM
from wifislam.models.persistence import load_model
from wifislam.models.registry import METHODS

_SKLEARN_CHECKS = [
    "check_no_attributes_set_in_init",
    "check_parameters_default_constructible",
    "check_get_params_invariance",
    "check_set_params",
    "check_estimator_cloneable",
    "check_estimator_repr",
    "check_do_not_raise_errors_in_init_or_set_params",
    "check_estimator_tags_renamed",
    "check_valid_tag_types",
    "check_mixin_order",
]
LATENT = [n for n, m in METHODS.items() if m.label_free]

#: tiny settings: a few iterations on the synthetic trace
QUICK = {
    "dglvm": dict(latent_dim=2, num_inducing=8, max_iter=3, init_noise_iters=1),
    "bgplvm": dict(latent_dim=2, num_inducing=8, max_iter=3, init_noise_iters=1),
    "gplvm": dict(max_iter=3),
    "isomap": dict(),
    "graphslam": dict(max_iter=20),
}
#: the methods that need each walk's inertial streams (PDR): they get a simulated phone walk
NEEDS_INERTIAL = {"graphslam"}


def synthetic_walk(n=40, p=8, seed=0):
    """A loop (40 m x 20 m) with smooth random RSSI fields, in dBm."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pos = np.c_[20 * np.cos(t), 10 * np.sin(t)]
    W = rng.normal(scale=1 / 8.0, size=(2, p, 6))
    b = rng.uniform(0, 2 * np.pi, (p, 6))
    f = np.cos(np.einsum("nd,dpk->npk", pos, W) + b).sum(-1) / np.sqrt(3)
    rssi = np.minimum(-60 + 10 * f + rng.standard_normal((n, p)), -20.0)
    return ScanTrace(rssi=rssi, times=2.0 * np.arange(n), ap_ids=[f"ap{j}" for j in range(p)],
                     positions=pos, name="synthetic")


@pytest.fixture(scope="module")
def walk():
    return synthetic_walk()


@pytest.fixture(scope="module")
def imu_walks():
    """Two short simulated phone walks with inertial streams (for NEEDS_INERTIAL)."""
    from wifislam.data.simulator import simulate

    return simulate(seed=0, laps=0.4, speed=1.0, n_traces=2, concatenate=True,
                    imu=True).select_aps(min_scans=1)


def _trace(method, walk, imu_walks):
    return imu_walks if method in NEEDS_INERTIAL else walk


def _quick(method):
    return METHODS[method].model_class()(**QUICK[method])


def _fitted_state(model):
    """The attributes that are not settings."""
    params = set(model.get_params(deep=False))
    return {k: v for k, v in vars(model).items() if k not in params}


# ---------------------------------------------------------------------- scikit-learn's checks
@pytest.mark.parametrize("check", _SKLEARN_CHECKS)
@pytest.mark.parametrize("method", list(METHODS))
def test_sklearn_check(method, check):
    cls = METHODS[method].model_class()
    getattr(estimator_checks, check)(cls.__name__, cls())


@pytest.mark.parametrize("method", list(METHODS))
def test_explicit_constructor_clone_and_repr(method):
    cls = METHODS[method].model_class()
    kinds = {p.kind for p in inspect.signature(cls.__init__).parameters.values()}
    assert not kinds & {inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL}
    model = cls()
    again = clone(model)
    assert type(again) is cls and again.get_params() == model.get_params()
    assert repr(model) == f"{cls.__name__}()"  # only non-default settings are shown


def test_get_params_returns_the_values_given():
    pre = Preprocessing("nan-floor", floor_dbm=-88.0)
    start = np.zeros((40, 2))
    model = DGLVM(latent_dim=2, preprocessing=pre, init=start)
    p = model.get_params()
    assert p["preprocessing"] is pre and p["init"] is start and "callback" not in p
    assert repr(BayesianGPLVM(latent_dim=2)) == "BayesianGPLVM(latent_dim=2)"
    assert model.set_params(latent_dim=3, motion_prior=1.0) is model
    assert model.latent_dim == 3 and model.motion_prior == 1.0
    with pytest.raises(ValueError, match="Invalid parameter 'latent_dimension'"):
        model.set_params(latent_dimension=3)
    # the JSON form model.json records
    js = model.settings_json()
    json.dumps(js)
    assert js["preprocessing"] == pre.to_dict() and js["init"] == start.tolist()
    assert list(js) == list(inspect.signature(DGLVM).parameters)
    back = DGLVM._settings_from_json(js)
    assert back["preprocessing"] == pre and np.array_equal(back["init"], start)
    assert DGLVM._settings_from_json(DGLVM().settings_json())["preprocessing"] == "auto"
    # a method name as it was saved before "auto" still loads as that name
    old = {**DGLVM().settings_json(), "preprocessing": Preprocessing("uw-classic").to_dict()}
    assert DGLVM._settings_from_json(old)["preprocessing"] == "uw-classic"


def test_bayesian_gplvm_defaults():
    p = BayesianGPLVM().get_params()
    assert p["diversity"] == 0.0 and p["dynamics"] is False
    assert set(p) == set(DGLVM().get_params())
    sig = inspect.signature(BayesianGPLVM).parameters  # the DGLVM's, its own defaults
    assert list(sig) == list(inspect.signature(DGLVM).parameters)
    assert all(q.kind is inspect.Parameter.KEYWORD_ONLY for q in sig.values())
    assert sig["dynamics"].default is False and sig["diversity"].default == 0.0
    with pytest.raises(TypeError, match="unexpected setting"):
        BayesianGPLVM(diversty=0.1)


@pytest.mark.parametrize("method", LATENT)
def test_uniform_fit_signature_and_resume(method, walk):
    cls = METHODS[method].model_class()
    params = inspect.signature(cls.fit).parameters
    assert list(params) == ["self", "trace", "anchors", "checkpoint", "should_stop", "resume",
                            "callback"]
    assert all(params[k].kind is inspect.Parameter.KEYWORD_ONLY and params[k].default is None
               for k in ("anchors", "checkpoint", "should_stop", "resume", "callback"))
    assert "callback" not in inspect.signature(cls).parameters  # a fit's input, not a setting
    assert cls.supports_callback is (method in ("dglvm", "bgplvm", "gplvm"))
    assert cls.supports_anchors is (method in ("dglvm", "bgplvm", "graphslam"))
    assert cls.supports_resume is (method in ("dglvm", "bgplvm"))
    if not cls.supports_resume:
        with pytest.raises(WifiSlamError, match="cannot resume"):
            _quick(method).fit(walk, resume=object())


def test_errors_module_does_not_import_sklearn():
    code = "import sys, wifislam.errors; assert 'sklearn' not in sys.modules, 'sklearn loaded'"
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------------- not fitted
@pytest.mark.parametrize("method", LATENT)
def test_unfitted_model_raises_not_fitted_error(method, walk, tmp_path):
    model = METHODS[method].model_class()()
    calls = [lambda: model.localize(walk), lambda: model.transform(walk),
             lambda: model.latent_map(), lambda: model.metric_weights(),
             lambda: model.map_dims_, lambda: model.latent_dim_, lambda: model.save(tmp_path)]
    if hasattr(model, "predict_signal"):
        calls.append(lambda: model.predict_signal(np.zeros((1, 2))))
    for call in calls:
        with pytest.raises(NotFittedError, match="not fitted yet"):
            call()
    assert issubclass(NotFittedError, (WifiSlamError, ValueError, AttributeError))
    assert not hasattr(model, "latent_dim_")  # an AttributeError, as in scikit-learn
    with pytest.raises(SklearnNotFittedError):
        check_is_fitted(model)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize("method", ["knn", "gpr"])
def test_unfitted_fingerprinting_raises_not_fitted_error(method):
    model = METHODS[method].model_class()()
    with pytest.raises(NotFittedError, match=r"call fit\(Y, positions\)"):
        model.predict(np.zeros((1, 3)))
    with pytest.raises(SklearnNotFittedError):
        check_is_fitted(model)
    Y = np.random.default_rng(0).standard_normal((6, 3))
    model.fit(Y, np.c_[Y[:, 0], Y[:, 1]])
    check_is_fitted(model)
    assert model.predict(Y).shape == (6, 2)


# ---------------------------------------------------------------------- fit on a trace
@pytest.mark.parametrize("method", LATENT)
def test_fit_contract_on_a_trace(method, walk, imu_walks):
    """check_estimators_fit_returns_self, check_fit_check_is_fitted,
    check_estimators_overwrite_params, check_dont_overwrite_parameters, check_fit_idempotent
    and check_estimators_pickle, on a trace."""
    walk = _trace(method, walk, imu_walks)
    model = _quick(method)
    given = model.get_params()
    shown = {k: repr(v) for k, v in given.items()}
    assert model.fit(walk) is model
    check_is_fitted(model)
    after = model.get_params()
    assert after.keys() == given.keys()
    for k, v in given.items():  # the settings are the same objects, unchanged
        assert after[k] is v and repr(after[k]) == shown[k], k
    public = [k for k in vars(model) if not k.startswith("_") and not k.endswith("_")]
    assert set(public) == set(given)  # fit adds only attributes ending in "_" (or private)
    loc = model.localize(walk)
    again = clone(model).fit(walk).localize(walk)
    np.testing.assert_array_equal(again.latent_mean, loc.latent_mean)
    np.testing.assert_array_equal(again.nearest_scan, loc.nearest_scan)
    unpickled = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(unpickled.localize(walk).latent_mean, loc.latent_mean)


@pytest.mark.parametrize("method", LATENT)
def test_failed_refit_leaves_the_previous_fit(method, walk, imu_walks):
    walk = _trace(method, walk, imu_walks)
    model = _quick(method).fit(walk)
    loc = model.localize(walk)  # (fills the prediction caches too)
    state = _fitted_state(model)
    bad_setting = "num_inducing" if "num_inducing" in model.get_params() else "n_neighbors"
    good = model.get_params()[bad_setting]
    model.set_params(**{bad_setting: 0})
    with pytest.raises(WifiSlamError, match=bad_setting):
        model.fit(walk)
    model.set_params(**{bad_setting: good})
    with pytest.raises(WifiSlamError, match="ScanTrace"):
        model.fit(walk.rssi)
    if method != "isomap":  # an init array of the wrong shape fails after the preprocessing
        model.set_params(init=np.zeros((walk.n_scans - 1, 2)))
        with pytest.raises(WifiSlamError, match="expected"):
            model.fit(walk)
    now = _fitted_state(model)
    assert now.keys() == state.keys()
    assert all(now[k] is state[k] for k in state)  # every fitted attribute as it was
    np.testing.assert_array_equal(model.localize(walk).latent_mean, loc.latent_mean)


@pytest.mark.parametrize("cls", [DGLVM, GPLVMWiFiSLAM])
def test_refit_resets_the_attributes_of_an_earlier_fit(cls, walk):
    quick = QUICK["dglvm" if cls is DGLVM else "gplvm"]
    model = cls(dynamics=True, back_constraints=True, **quick).fit(walk)
    assert model.timescale_ is not None and model.back_constraint_ is not None
    assert "A" in model.params_
    model._some_cache = 1  # noqa: SLF001 - a private cache of the earlier fit
    model.set_params(dynamics=False, back_constraints=False).fit(walk)
    assert model.timescale_ is None and model.back_constraint_ is None
    assert "A" not in model.params_ and not hasattr(model, "_some_cache")
    fresh = cls(dynamics=False, back_constraints=False, **quick).fit(walk)
    assert _fitted_state(model).keys() == _fitted_state(fresh).keys()
    np.testing.assert_array_equal(model.latent_mean_, fresh.latent_mean_)
    assert model.params_.keys() == fresh.params_.keys()


def test_map_gplvm_honours_should_stop_and_checkpoint(walk):
    seen = []
    model = GPLVMWiFiSLAM(max_iter=50).fit(walk, checkpoint=seen.append,
                                           should_stop=lambda: len(seen) >= 3)
    assert model.fit_result_.n_iter == 3 and not model.fit_result_.converged
    assert [p.n_iter for p in seen] == [1, 2, 3]
    np.testing.assert_array_equal(seen[-1].params["A"], model.params_["A"])


@pytest.mark.parametrize("method", ["dglvm", "gplvm"])
def test_fit_calls_its_callback_after_every_iteration(method, walk):
    seen = []
    model = _quick(method).fit(walk, callback=lambda it, obj: seen.append((it, obj)))
    history = model.fit_result_.objective_history
    assert len(seen) == model.fit_result_.n_iter == len(history) - 1 > 0
    assert [obj for _, obj in seen] == history[1:]


def test_isomap_ignores_the_fit_hooks(walk):
    a = IsomapSLAM().fit(walk, checkpoint=lambda p: None, should_stop=lambda: True,
                         callback=lambda it, obj: None)
    np.testing.assert_array_equal(a.latent_mean_, IsomapSLAM().fit(walk).latent_mean_)


@pytest.mark.parametrize("method", LATENT)
def test_saved_settings_come_back_as_given(method, walk, imu_walks, tmp_path):
    walk = _trace(method, walk, imu_walks)
    model = _quick(method).fit(walk)
    model.save(tmp_path / "m")
    again = load_model(tmp_path / "m")
    assert again.get_params() == model.get_params()  # "uw-classic", not its dict
    assert again.settings_json() == model.settings_json()
    np.testing.assert_array_equal(again.train_signals_, model.train_signals_)
    assert isinstance(again, LatentModel)


@pytest.mark.parametrize("cls", [DGLVM, BayesianGPLVM, GPLVMWiFiSLAM])
@pytest.mark.parametrize("setting", ["latent_dim", "num_inducing"])
def test_gp_models_refuse_an_empty_latent_space_or_no_inducing_points(cls, setting):
    with pytest.raises(WifiSlamError, match=f"{setting} must be >= 1, got 0"):
        cls(**{setting: 0})._validate_params()
