"""Saving and loading fitted models (wifislam.models.persistence), and the UW end-to-end check."""

import json

import numpy as np
import pytest

from wifislam.data import load
from wifislam.data.simulator import simulate
from wifislam.errors import ModelFileError, WifiSlamError
from wifislam.models.dglvm import DGLVM
from wifislam.models.persistence import SCHEMA_VERSION, load_model, model_paths, save_model


@pytest.fixture(scope="module")
def walk():
    tr = simulate(seed=1, laps=2)
    return tr.train, tr.test


@pytest.fixture(scope="module")
def fitted(walk):
    # the same settings (shapes) as the short fits of test_bgplvm: one compilation per session
    return DGLVM(latent_dim=2, num_inducing=30, diversity=0.01, dynamics=True, max_iter=30,
                 init_noise_iters=10, seed=0).fit(walk[0])


@pytest.fixture(scope="module")
def saved(fitted, tmp_path_factory):
    folder = tmp_path_factory.mktemp("model")
    save_model(fitted, folder)
    return folder


def _copy(saved, tmp_path):
    npz, js = model_paths(saved)
    dst = tmp_path / "m"
    dst.mkdir()
    (dst / "model.npz").write_bytes(npz.read_bytes())
    (dst / "model.json").write_bytes(js.read_bytes())
    return dst


def test_round_trip_gives_identical_localization(walk, fitted, saved):
    test = walk[1]
    loaded = load_model(saved)
    assert type(loaded) is DGLVM
    np.testing.assert_array_equal(loaded.latent_mean_, fitted.latent_mean_)
    np.testing.assert_array_equal(loaded.lengthscales_, fitted.lengthscales_)
    assert loaded.elbo_ == fitted.elbo_
    assert loaded.ap_ids_ == fitted.ap_ids_
    a, b = fitted.localize(test), loaded.localize(test)
    np.testing.assert_array_equal(a.nearest_scan, b.nearest_scan)
    np.testing.assert_allclose(b.latent_mean, a.latent_mean, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.positions, b.positions)
    # and via the .json / .npz paths and the model's own save
    npz, js = model_paths(saved)
    assert type(load_model(js)) is DGLVM and type(load_model(npz)) is DGLVM


def test_model_save_method(fitted, tmp_path):
    npz, js = fitted.save(tmp_path / "x.npz")
    assert npz.name == "x.npz" and js.name == "x.json"
    meta = json.loads(js.read_text())
    assert meta["format"] == "wifislam-model" and meta["schema_version"] == SCHEMA_VERSION
    assert meta["method"] == "dglvm"
    with np.load(npz, allow_pickle=False) as z:  # no pickled objects
        assert set(meta["arrays"]) <= set(z.files)


def test_corrupt_npz(saved, tmp_path):
    d = _copy(saved, tmp_path)
    (d / "model.npz").write_bytes(b"PK\x03\x04 this is not a zip archive" * 10)
    with pytest.raises(ModelFileError, match="model.npz"):
        load_model(d)


def test_truncated_json(saved, tmp_path):
    d = _copy(saved, tmp_path)
    text = (d / "model.json").read_text()
    (d / "model.json").write_text(text[: len(text) // 2])
    with pytest.raises(ModelFileError, match="model.json"):
        load_model(d)


@pytest.mark.parametrize("content", ['{"hello": 1}', "[1, 2, 3]", '"wifislam-model"', "null"])
def test_foreign_json(saved, tmp_path, content):
    d = _copy(saved, tmp_path)
    (d / "model.json").write_text(content)
    with pytest.raises(ModelFileError, match="model.json"):
        load_model(d)


def test_other_schema_version(saved, tmp_path):
    d = _copy(saved, tmp_path)
    meta = json.loads((d / "model.json").read_text())
    meta["schema_version"] = SCHEMA_VERSION + 1
    (d / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="model.json") as exc:
        load_model(d)
    assert str(SCHEMA_VERSION + 1) in str(exc.value)


@pytest.mark.parametrize("drop", ["latent_mean", "params/mu", "inducing"])
def test_missing_array(saved, tmp_path, drop):
    d = _copy(saved, tmp_path)
    with np.load(d / "model.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != drop}
    np.savez(d / "model.npz", **arrays)
    with pytest.raises(ModelFileError, match="model.npz") as exc:
        load_model(d)
    assert drop in str(exc.value)


def test_missing_file(saved, tmp_path):
    d = _copy(saved, tmp_path)
    (d / "model.npz").unlink()
    with pytest.raises(ModelFileError, match="model.npz"):
        load_model(d)


# ---------------------------------------------------------------------- UW, end to end
@pytest.mark.slow
@pytest.mark.realdata
def test_uw_fit_save_load_localize(shared_data, tmp_path):
    path = shared_data / "uw_robot_wireless" / "uw-floor.txt"
    if not path.is_file():
        pytest.skip(f"{path} not available")
    tr = load(path)
    model = DGLVM(latent_dim=2, num_inducing=30, diversity=0.01, dynamics=True, max_iter=300,
                  seed=0).fit(tr.train)
    save_model(model, tmp_path)
    loaded = load_model(tmp_path)
    loc = loaded.localize(tr.test)
    err = loc.errors
    assert np.isfinite(err[loc.placed]).all()
    assert np.nanmean(err) < 5.0  # the notes: labelled kNN k = 1 gets 2.58 m on this split


# ---------------------------------------------------------------------- hostile model files
def _rewrite_npz(d, **replace):
    """Rewrite ``d/model.npz`` with members replaced (a value of None drops one); any extra
    member is added as given (raw bytes are written as the member's .npy content)."""
    import zipfile

    src = (d / "model.npz").read_bytes()
    import io

    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(src)) as zin, zipfile.ZipFile(out, "w") as zout:
        for info in zin.infolist():
            key = info.filename[:-4]
            if key in replace:
                continue
            zout.writestr(info, zin.read(info))
        for key, value in replace.items():
            if value is None:
                continue
            if isinstance(value, bytes):
                zout.writestr(key + ".npy", value, compress_type=zipfile.ZIP_DEFLATED)
            else:
                buf = io.BytesIO()
                np.save(buf, value, allow_pickle=True)
                zout.writestr(key + ".npy", buf.getvalue())
    (d / "model.npz").write_bytes(out.getvalue())


def test_saved_json_declares_dtype_and_shape(fitted, saved):
    meta = json.loads(model_paths(saved)[1].read_text())
    assert set(meta["array_specs"]) == set(meta["arrays"])
    spec = meta["array_specs"]["latent_mean"]
    assert spec == {"dtype": "<f8", "shape": list(fitted.latent_mean_.shape)}


def test_undeclared_members_are_not_read(saved, tmp_path):
    d = _copy(saved, tmp_path)
    # an object array (needs pickle) and a deflate bomb header: neither is in model.json
    _rewrite_npz(d, evil=np.array([{"a": 1}], dtype=object),
                 bomb=_npy_header((10**12,)) + bytes(1000))
    assert type(load_model(d)) is DGLVM


def _npy_header(shape, dtype="<f8") -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False,
                                               "shape": shape})
    return buf.getvalue()


def test_declared_member_of_other_shape_is_refused(saved, tmp_path):
    d = _copy(saved, tmp_path)
    _rewrite_npz(d, latent_mean=np.zeros((3, 7)))
    with pytest.raises(ModelFileError, match="latent_mean.*shape") as exc:
        load_model(d)
    assert "model.npz" in str(exc.value)


def test_declared_member_claiming_more_than_it_holds_is_refused(saved, tmp_path):
    d = _copy(saved, tmp_path)
    meta = json.loads((d / "model.json").read_text())
    meta["array_specs"]["latent_mean"]["shape"] = [10**6, 10**6]  # model.json agrees: 8 TB
    (d / "model.json").write_text(json.dumps(meta))
    _rewrite_npz(d, latent_mean=_npy_header((10**6, 10**6)) + bytes(800))
    with pytest.raises(ModelFileError, match="latent_mean"):
        load_model(d)


def test_object_member_declared_is_refused(saved, tmp_path):
    d = _copy(saved, tmp_path)
    meta = json.loads((d / "model.json").read_text())
    del meta["array_specs"]  # a file written without specs: the header checks still apply
    (d / "model.json").write_text(json.dumps(meta))
    _rewrite_npz(d, latent_mean=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ModelFileError, match="latent_mean.*object"):
        load_model(d)


def test_a_model_saved_with_the_retired_starting_values_loads_or_says_why():
    """init_variance, init_snr, init_timescale and diversity_jitter are constants now: a
    model.json holding them at those values reads without them; another value is refused by
    name (the fit it describes cannot be reproduced)."""
    from wifislam.models.dglvm import RETIRED_SETTINGS

    saved = {"latent_dim": 2, **RETIRED_SETTINGS}
    assert DGLVM._settings_from_json(saved) == {"latent_dim": 2}
    with pytest.raises(WifiSlamError, match="saved with init_snr=50.0.*now fixed at 100.0"):
        DGLVM._settings_from_json({**saved, "init_snr": 50.0})
