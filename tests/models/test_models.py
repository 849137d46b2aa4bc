"""The scikit-learn-style models: API contract, determinism, persistence, composability."""

from __future__ import annotations

import json
import os
import warnings

import numpy as np
import pytest

from mmdelm.models import (
    MMDELM,
    BaseModel,
    DeepELM,
    ELMAEStack,
    ELMAutoEncoder,
    ELMClassifier,
    ModelFileError,
    NotFittedError,
    RidgeReadout,
    ShallowFusionELM,
    Standardizer,
    clone,
    load,
)


def _data(n=160, d1=14, d2=6, n_classes=2, seed=0):
    rng = np.random.default_rng(seed)
    X1 = rng.standard_normal((n, d1)) * rng.uniform(0.5, 20, d1) + rng.uniform(-5, 5, d1)
    X2 = rng.standard_normal((n, d2)) + 3.0
    score = X1[:, 0] / X1[:, 0].std() + X2[:, 1] - 3.0 + 0.3 * rng.standard_normal(n)
    if n_classes == 2:
        y = (score > 0).astype(int)
    else:
        y = np.digitize(score, np.quantile(score, np.linspace(0, 1, n_classes + 1)[1:-1]))
    return X1, X2, y


# (factory, takes a list of modalities?)
MODELS = {
    "elm": (lambda **kw: ELMClassifier(**{"n_hidden": 40, "lam": 1e3, **kw}), False),
    "deep": (lambda **kw: DeepELM(**{"n_hidden": 30, "n_layers": 2, "lam": 1e3, **kw}), False),
    "shallow": (lambda **kw: ShallowFusionELM(**{"n_hidden": 25, "lam": 1e3, "n_layers": 3, **kw}), True),
    "mmdelm": (lambda **kw: MMDELM(**{"n_hidden": 24, "lam": 1e3, "k1": 2, "k2": 2, **kw}), True),
}


def _inputs(kind, X1, X2):
    return [X1, X2] if MODELS[kind][1] else X1


def _fit(kind, seed=0, data=None, **kw):
    X1, X2, y = data if data is not None else _data()
    model = MODELS[kind][0](random_state=seed, **kw)
    model.fit(_inputs(kind, X1, X2), y)
    return model, _inputs(kind, X1, X2), y


# ---------------------------------------------------------------------------------------------
# API contract


@pytest.mark.parametrize("kind", list(MODELS))
def test_fit_predict_score_shapes(kind):
    model, X, y = _fit(kind)
    pred = model.predict(X)
    assert pred.shape == y.shape and set(np.unique(pred)) <= set(model.classes_)
    S = model.decision_function(X)
    assert S.shape == (len(y), 2) and S.dtype == np.float32
    P = model.predict_proba(X)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    assert (P >= 0).all() and (P <= 1).all()
    unique = (P == P.max(axis=1, keepdims=True)).sum(axis=1) == 1  # rows without clipped ties
    np.testing.assert_array_equal(np.argmax(P, axis=1)[unique], np.argmax(S, axis=1)[unique])
    assert model.score(X, y) > 0.7
    np.testing.assert_array_equal(model.classes_, [0, 1])


@pytest.mark.parametrize("kind", list(MODELS))
def test_get_params_set_params_round_trip(kind):
    model = MODELS[kind][0](random_state=3)
    params = model.get_params()
    again = type(model)(**params)
    assert again.get_params() == params
    model.set_params(lam=0.5, dtype="float64")
    assert model.get_params()["lam"] == 0.5 and model.get_params()["dtype"] == "float64"
    assert clone(model).get_params() == model.get_params()
    with pytest.raises(ValueError, match="invalid parameter"):
        model.set_params(no_such_param=1)
    assert type(model).__name__ in repr(model)


@pytest.mark.parametrize(
    "kind,bad",
    [
        ("elm", {"n_hidden": -3}),
        ("elm", {"lam": -1.0}),
        ("elm", {"dtype": "int8"}),
        ("elm", {"weights": "bogus"}),
        ("deep", {"n_hidden": (10, 0)}),
        ("deep", {"n_hidden": (10, 10, 10)}),
        ("deep", {"solver": "magic"}),
        ("deep", {"lam_ae": -2.0}),
        ("shallow", {"n_layers": -1}),
        ("mmdelm", {"k1": -1}),
        ("mmdelm", {"modality_names": ("a", "a")}),
        ("mmdelm", {"targets": "nope"}),
        ("mmdelm", {"random_state": -5}),
    ],
)
def test_init_does_no_work_errors_come_at_fit(kind, bad):
    factory = MODELS[kind][0]
    model = factory(**bad)  # must not raise
    for k, v in bad.items():
        assert getattr(model, k) == v  # stored unchanged
    X1, X2, y = _data(n=40)
    with pytest.raises(ValueError):
        model.fit(_inputs(kind, X1, X2), y)


@pytest.mark.parametrize("kind", list(MODELS))
def test_not_fitted(kind):
    model = MODELS[kind][0](random_state=0)
    X1, X2, _y = _data(n=10)
    with pytest.raises(NotFittedError):
        model.predict(_inputs(kind, X1, X2))


# ---------------------------------------------------------------------------------------------
# determinism


@pytest.mark.parametrize("kind", list(MODELS))
def test_same_seed_same_predictions_different_seed_different(kind):
    a, X, _ = _fit(kind, seed=7)
    b, _, _ = _fit(kind, seed=7)
    c, _, _ = _fit(kind, seed=8)
    np.testing.assert_array_equal(a.decision_function(X), b.decision_function(X))
    assert not np.array_equal(a.decision_function(X), c.decision_function(X))


def test_random_state_none_draws_and_records_a_seed():
    X1, X2, y = _data()
    a = MMDELM(n_hidden=16, random_state=None).fit([X1, X2], y)
    b = MMDELM(n_hidden=16, random_state=a.seed_).fit([X1, X2], y)
    np.testing.assert_array_equal(a.decision_function([X1, X2]), b.decision_function([X1, X2]))


# ---------------------------------------------------------------------------------------------
# persistence


@pytest.mark.parametrize("kind", list(MODELS))
def test_save_load_predicts_bit_identically(kind, tmp_path):
    model, X, _ = _fit(kind, seed=2)
    path = tmp_path / "sub" / f"{kind}.npz"
    model.save(path)
    assert sorted(os.listdir(path.parent)) == [path.name]  # one file, no temporary left
    with np.load(path, allow_pickle=False) as z:  # no pickle inside
        assert "__meta__" in z.files
        for k in z.files:
            z[k]
    loaded = load(path)
    assert type(loaded) is type(model)
    assert loaded.get_params() == model.get_params()
    np.testing.assert_array_equal(loaded.decision_function(X), model.decision_function(X))
    np.testing.assert_array_equal(loaded.predict(X), model.predict(X))
    np.testing.assert_array_equal(loaded.predict_proba(X), model.predict_proba(X))
    assert type(model).load(path).score(X, model.predict(X)) == 1.0


def test_save_load_string_labels_and_class_check(tmp_path):
    X1, X2, y = _data(n_classes=3)
    labels = np.array(["cup", "pen", "box"])[y]
    model = MMDELM(n_hidden=20, random_state=0, dtype="float64").fit([X1, X2], labels)
    model.save(tmp_path / "m.npz")
    loaded = MMDELM.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(loaded.predict([X1, X2]), model.predict([X1, X2]))
    assert loaded.classes_.tolist() == ["box", "cup", "pen"]
    with pytest.raises(TypeError):
        DeepELM.load(tmp_path / "m.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError):
        load(tmp_path / "other.npz")


@pytest.mark.parametrize("kind", list(MODELS))
def test_every_array_of_a_model_file_is_checked(kind, tmp_path):
    """Without any one of its arrays, with a NaN or one value less in it, or with an extra
    member, a file of every kind is refused in one line naming the file and the array."""
    model, _X, _y = _fit(kind, seed=1)
    model.save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as z:
        members = {k: z[k] for k in z.files}
    crafted = tmp_path / "crafted.npz"

    def refused(arrays, problem):
        with open(crafted, "wb") as fh:
            np.savez(fh, **arrays)
        with pytest.raises(ModelFileError) as info:
            load(crafted)
        message = str(info.value)
        assert message.startswith(f"{crafted}: ") and problem in message and "\n" not in message, message

    for name, array in members.items():
        if name == "__meta__":
            continue
        refused({k: v for k, v in members.items() if k != name}, f"array {name!r} is missing")
        refused({**members, name: array[..., :-1]}, "expected")
        if array.dtype.kind == "f":
            refused({**members, name: np.where(np.arange(array.size).reshape(array.shape) == 0, np.nan, array)
                     .astype(array.dtype)}, f"array {name!r} holds 1 NaN or infinite values")
    refused({**members, "extra": np.zeros(1)}, "members ['extra'] belong to no part")


class ScaledELM(BaseModel):
    """A user's model with no persistence code of its own: an ELM on its input times ``gain``,
    with fitted attributes of every kind the generic state saves."""

    def __init__(self, n_hidden: int = 20, gain: float = 1.0, random_state: int = 0):
        self.n_hidden = n_hidden
        self.gain = gain
        self.random_state = random_state

    def fit(self, X, y):
        self.elm_ = ELMClassifier(n_hidden=self.n_hidden, random_state=self.random_state).fit(np.asarray(X) * self.gain, y)
        self.classes_ = self.elm_.classes_
        self.n_features_in_ = self.elm_.n_features_in_
        self.offsets_ = (0.5, np.float32(2.0))  # a tuple and a numpy scalar: saved as JSON
        self.note_ = None
        self._cache = object()  # private: not fitted state, not saved
        return self

    def decision_function(self, X):
        return self.elm_.decision_function(np.asarray(X) * self.gain)


def test_a_model_without_persistence_code_is_saved_as_its_fitted_attributes(tmp_path):
    X1, _X2, y = _data()
    model = ScaledELM(n_hidden=30, gain=2.0).fit(X1, y)
    model.save(tmp_path / "m.npz")
    loaded = load(tmp_path / "m.npz")
    assert type(loaded) is ScaledELM and loaded.get_params() == model.get_params()
    np.testing.assert_array_equal(loaded.decision_function(X1), model.decision_function(X1))
    np.testing.assert_array_equal(loaded.classes_, model.classes_)
    assert loaded.n_features_in_ == 14 and loaded.offsets_ == [0.5, 2.0] and loaded.note_ is None
    assert not hasattr(loaded, "_cache") and type(loaded.elm_) is ELMClassifier
    with np.load(tmp_path / "m.npz") as z:
        assert sorted(z.files) == ["__meta__", "classes_", "elm_.bias", "elm_.input_weights",
                                   "elm_.readout.classes", "elm_.readout.coef", "elm_.standardizer.constant",
                                   "elm_.standardizer.mean", "elm_.standardizer.scale"]


def test_a_fitted_attribute_that_cannot_be_saved_is_named(tmp_path):
    X1, _X2, y = _data()
    model = ScaledELM().fit(X1, y)
    model.table_ = {"a": 1}
    with pytest.raises(ValueError, match=r"ScaledELM\.table_ is a dict: a fitted attribute must be"):
        model.save(tmp_path / "m.npz")
    model.table_ = np.array([object()])
    with pytest.raises(ValueError, match=r"ScaledELM\.table_ is a object array"):
        model.save(tmp_path / "m.npz")
    assert not (tmp_path / "m.npz").exists()


class ForgetfulELM(ScaledELM):
    """A user's model whose own ``_set_state`` restores nothing."""

    def _set_state(self, state, arrays):
        pass


def test_a_model_that_its_state_leaves_unfitted_is_refused_when_loaded(tmp_path):
    X1, _X2, y = _data()
    ForgetfulELM().fit(X1, y).save(tmp_path / "m.npz")
    with pytest.raises(ModelFileError) as info:
        load(tmp_path / "m.npz")
    assert str(info.value) == (f"{tmp_path / 'm.npz'}: its ForgetfulELM is not fitted once its state is restored "
                               "(no 'n_features_in_' after _set_state)")


def test_a_crafted_file_of_a_model_saved_as_its_attributes_is_refused(tmp_path):
    """Attribute names are checked before anything is set on a model (no private or dunder
    attribute), and the arrays and nested models as for the library's classes."""
    X1, _X2, y = _data()
    ScaledELM().fit(X1, y).save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as z:
        doc = json.loads(str(z["__meta__"][()]))
        members = {k: z[k] for k in z.files if k != "__meta__"}
    crafted = tmp_path / "crafted.npz"

    def refused(problem, state=None, **arrays):
        with open(crafted, "wb") as fh:
            np.savez(fh, __meta__=np.array(json.dumps({**doc, "state": state or doc["state"]})),
                     **{**members, **arrays})
        with pytest.raises(ModelFileError) as info:
            load(crafted)
        message = str(info.value)
        assert message.startswith(f"{crafted}: ") and problem in message and "\n" not in message, message

    state = doc["state"]
    refused("attribute '__class__'", {**state, "attributes": {"__class__": 1}})
    refused("attribute '_cache'", {**state, "attributes": {**state["attributes"], "_cache": 1}})
    refused("expected a number, string, bool, null or a list",
            {**state, "attributes": {**state["attributes"], "note_": {"x": 1}}})
    refused("array 'weights_' is missing", {**state, "arrays": [*state["arrays"], "weights_"]})
    refused("saved more than once", {**state, "arrays": [*state["arrays"], "note_"], }, note_=np.zeros(2))
    refused("array 'elm_.bias' holds 20 NaN", **{"elm_.bias": np.full_like(members["elm_.bias"], np.nan)})
    refused("models.elm_.class: expected a string", {**state, "models": {"elm_": {**state["models"]["elm_"], "class": 3}}})
    refused("unknown model class 'Nope'", {**state, "models": {"elm_": {**state["models"]["elm_"], "class": "Nope"}}})
    refused("members ['spare_'] belong to no part", spare_=np.zeros(2))


def test_save_unfitted_fails(tmp_path):
    with pytest.raises(NotFittedError):
        DeepELM().save(tmp_path / "x.npz")


# ---------------------------------------------------------------------------------------------
# classes


@pytest.mark.parametrize("kind", list(MODELS))
def test_multiclass(kind):
    data = _data(n=240, n_classes=4, seed=1)
    model, X, y = _fit(kind, data=data)
    assert model.classes_.tolist() == [0, 1, 2, 3]
    assert model.decision_function(X).shape == (240, 4)
    assert model.score(X, y) > 0.45  # chance is 0.25
    assert set(np.unique(model.predict(X))) <= {0, 1, 2, 3}


def test_single_class_is_rejected():
    X1, X2, _ = _data(n=30)
    with pytest.raises(ValueError, match="2 classes"):
        MMDELM(n_hidden=8, random_state=0).fit([X1, X2], np.zeros(30))
    with pytest.raises(ValueError, match="2 classes"):
        ELMClassifier(n_hidden=8, random_state=0).fit(X1, np.zeros(30))


def test_plus_minus_one_targets_and_sigmoid_output_keep_predictions_sensible():
    X1, X2, y = _data()
    a = DeepELM(n_hidden=30, n_layers=1, lam=10.0, random_state=0).fit(X1, y)
    b = DeepELM(n_hidden=30, n_layers=1, lam=10.0, random_state=0, output_activation="sigmoid").fit(X1, y)
    np.testing.assert_array_equal(a.predict(X1), b.predict(X1))  # g() is monotone
    assert (b.decision_function(X1) > 0).all() and (b.decision_function(X1) < 1).all()
    c = DeepELM(n_hidden=30, n_layers=1, lam=10.0, random_state=0, targets="plus_minus_one").fit(X1, y)
    assert c.score(X1, y) > 0.7
    T = c.readout_.encode_targets(y)
    assert set(np.unique(T)) == {-1.0, 1.0}


# ---------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("kind", list(MODELS))
def test_bad_input_raises_clear_value_errors(kind):
    model, X, y = _fit(kind)
    X1, X2, _ = _data()
    if MODELS[kind][1]:
        with pytest.raises(ValueError, match="features"):
            model.predict([X1[:, :-1], X2])
        with pytest.raises(ValueError, match="modalities"):
            model.predict([X1, X2, X2])
        with pytest.raises(ValueError, match="samples"):
            model.predict([X1, X2[:-1]])
        bad = X1.copy()
        bad[3, 2] = np.nan
        with pytest.raises(ValueError, match="NaN"):
            model.predict([bad, X2])
        with pytest.raises(ValueError, match="NaN"):
            MODELS[kind][0](random_state=0).fit([bad, X2], y)
        with pytest.raises(ValueError, match="lengths|samples"):
            MODELS[kind][0](random_state=0).fit([X1, X2], y[:-1])
    else:
        with pytest.raises(ValueError, match="features"):
            model.predict(X1[:, :-1])
        bad = X1.copy()
        bad[0, 0] = np.inf
        with pytest.raises(ValueError, match="NaN or infinity"):
            model.predict(bad)
        with pytest.raises(ValueError, match="NaN or infinity"):
            MODELS[kind][0](random_state=0).fit(bad, y)
        with pytest.raises(ValueError, match="lengths"):
            MODELS[kind][0](random_state=0).fit(X1, y[:-1])
        with pytest.raises(ValueError, match="2-D"):
            model.predict(X1[0])


# ---------------------------------------------------------------------------------------------
# building blocks and composability (the joint fitting, mmdelm.models.joint, relies on these)


def test_staged_composition_reproduces_mmdelm_exactly():
    X1, X2, y = _data(n=150)
    X1t, X2t, _ = _data(n=50, seed=9)
    seed, L, k1, k2 = 5, 20, 2, 2
    model = MMDELM(n_hidden=L, lam=3.0, k1=k1, k2=k2, random_state=seed).fit([X1, X2], y)

    # stage 1: per-modality standardisation and encoding, each from its own building blocks
    train_codes, test_codes = [], []
    for name, Xtr, Xte in (("rgb", X1, X1t), ("depth", X2, X2t)):
        std = Standardizer(dtype="float32").fit(Xtr)
        stack = ELMAEStack(layer_sizes=(L,) * k1, lam=3.0, random_state=seed, name=name)
        train_codes.append(stack.fit_transform(std.transform(Xtr)))
        test_codes.append(stack.transform(std.transform(Xte)))
    # stage 2: fusion
    shared = ELMAEStack(layer_sizes=(L,) * k2, lam=3.0, random_state=seed, name="shared")
    Htr = shared.fit_transform(np.concatenate(train_codes, axis=1))
    Hte = shared.transform(np.concatenate(test_codes, axis=1))
    # stage 3: classification
    readout = RidgeReadout(lam=3.0).fit(Htr, y)

    np.testing.assert_array_equal(readout.decision_function(Hte), model.decision_function([X1t, X2t]))
    np.testing.assert_array_equal(readout.predict(Hte), model.predict([X1t, X2t]))
    np.testing.assert_array_equal(readout.decision_function(Htr), model.decision_function([X1, X2]))
    np.testing.assert_array_equal(Hte, model.transform([X1t, X2t]))

    # the model's own plan builds the same parts
    rgb, depth, shared_piece = model.plan()
    assert rgb.stack.get_params()["name"] == "rgb" and rgb.stack.get_params()["random_state"] == seed
    assert shared_piece.inputs == ("rgb", "depth") and shared_piece.standardizer is None
    np.testing.assert_array_equal(shared_piece.stack.fit_transform(np.concatenate(train_codes, axis=1)), Htr)


def test_stack_prefix_and_continuation_are_the_same_layers():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((60, 10)).astype(np.float32)
    full = ELMAEStack(layer_sizes=(16, 16, 12, 12), random_state=4, name="rgb")
    code4 = full.fit_transform(X)
    head = ELMAEStack(layer_sizes=(16, 16), random_state=4, name="rgb")
    code2 = head.fit_transform(X)
    tail = ELMAEStack(layer_sizes=(12, 12), random_state=4, name="rgb", first_layer=2)
    np.testing.assert_array_equal(tail.fit_transform(code2), code4)
    for a, b in zip(full.layers_, head.layers_ + tail.layers_):
        np.testing.assert_array_equal(a.W_, b.W_)
    other = ELMAEStack(layer_sizes=(16, 16), random_state=4, name="depth").fit(X)
    assert not np.array_equal(other.layers_[0].W_, head.layers_[0].W_)


def test_deep_elm_named_rgb_equals_mmdelm_branch():
    X1, X2, y = _data()
    mm = MMDELM(n_hidden=18, k1=2, k2=1, random_state=6).fit([X1, X2], y)
    deep = DeepELM(n_hidden=18, n_layers=4, name="rgb", random_state=6).fit(X1, y)
    for i in range(2):
        np.testing.assert_array_equal(deep.piece("rgb").stack.layers_[i].W_, mm.piece("rgb").stack.layers_[i].W_)
    np.testing.assert_array_equal(
        deep.piece("rgb").stack.layers_[0].transform(deep.piece("rgb").standardizer.transform(X1)),
        mm.piece("rgb").stack.layers_[0].transform(mm.piece("rgb").standardizer.transform(X1)),
    )


def test_lam_ae_selects_the_autoencoder_lambda():
    X1, X2, y = _data()
    same = MMDELM(n_hidden=16, lam=7.0, random_state=0).fit([X1, X2], y)
    assert {l.lam for p in same.pieces_ for l in p.stack.layers_} == {7.0}
    own = MMDELM(n_hidden=16, lam=7.0, lam_ae=0.01, random_state=0).fit([X1, X2], y)
    assert {l.lam for p in own.pieces_ for l in p.stack.layers_} == {0.01}
    assert own.readout_.lam == 7.0
    assert not np.array_equal(same.decision_function([X1, X2]), own.decision_function([X1, X2]))


def test_readout_is_ridge_on_the_last_code():
    X1, _X2, y = _data()
    model = DeepELM(n_hidden=(25, 20), n_layers=2, lam=4.0, random_state=1, dtype="float64").fit(X1, y)
    H = model.transform(X1)
    T = np.eye(2)[y]
    beta = np.linalg.solve(np.eye(20) / 4.0 + H.T @ H, H.T @ T)  # eqs. (7), (15) on H_{k}
    np.testing.assert_allclose(model.readout_.coef_, beta, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(model.decision_function(X1), H @ beta, rtol=1e-8, atol=1e-10)


def test_elm_classifier_interpolates_with_many_neurons_and_huge_lambda():
    X1, _X2, y = _data(n=60)
    model = ELMClassifier(n_hidden=90, lam=1e10, random_state=0, dtype="float64").fit(X1, y)
    np.testing.assert_allclose(model.decision_function(X1), np.eye(2)[y], atol=1e-4)
    assert model.readout_.solve_info_.path == "dual"


def test_elm_classifier_hidden_layer_is_classic():
    X1, _X2, y = _data(n=50)
    model = ELMClassifier(n_hidden=30, random_state=0, dtype="float64", standardize=False).fit(X1, y)
    H = 1.0 / (1.0 + np.exp(-(X1 @ model.input_weights_ + model.bias_)))
    np.testing.assert_allclose(model.transform(X1), H, rtol=1e-12, atol=1e-15)
    assert model.input_weights_.shape == (14, 30)
    for w in ("uniform", "orthogonal"):
        assert ELMClassifier(n_hidden=30, random_state=0, weights=w).fit(X1, y).score(X1, y) > 0.6


def test_float64_models_compute_in_float64():
    X1, X2, y = _data()
    model = MMDELM(n_hidden=16, random_state=0, dtype="float64").fit([X1, X2], y)
    assert model.decision_function([X1, X2]).dtype == np.float64
    assert model.piece("shared").stack.layers_[0].W_.dtype == np.float64


def test_standardizer_handles_constant_features_and_uses_training_statistics():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((50, 4)) * [1, 10, 100, 0] + [0, 5, -3, 7.25]
    std = Standardizer().fit(X)
    Z = std.transform(X)
    assert Z.dtype == np.float32 and np.isfinite(Z).all()
    np.testing.assert_allclose(Z[:, :3].mean(axis=0), 0, atol=1e-5)
    np.testing.assert_allclose(Z[:, :3].std(axis=0), 1, atol=1e-5)
    np.testing.assert_array_equal(Z[:, 3], 0.0)
    Xt = rng.standard_normal((5, 4)) + 100.0
    np.testing.assert_allclose(std.transform(Xt), ((Xt - X.mean(0)) / np.where(X.std(0) > 0, X.std(0), 1)),
                               rtol=1e-5, atol=1e-4)
    assert not np.shares_memory(std.transform(Z.astype(np.float32)), Z)
    with pytest.raises(ValueError, match="features"):
        std.transform(X[:, :3])
    for data in (X, X.astype(np.float32), np.asfortranarray(X), (X * 1000).astype(np.int64)):
        np.testing.assert_array_equal(Standardizer().fit_transform(data), Standardizer().fit(data).transform(data))


def test_standardize_off_and_fit_input_does_not_modify_caller_data():
    X1, X2, y = _data()
    X1c, X2c = X1.copy(), X2.copy()
    MMDELM(n_hidden=12, random_state=0).fit([X1, X2], y)
    ShallowFusionELM(n_hidden=12, n_layers=2, random_state=0, standardize=False).fit([X1, X2], y)
    np.testing.assert_array_equal(X1, X1c)
    np.testing.assert_array_equal(X2, X2c)


def test_zero_depth_variants():
    X1, X2, y = _data()
    m = MMDELM(n_hidden=12, k1=0, k2=1, random_state=0).fit([X1, X2], y)
    assert [p.stack for p in m.pieces_[:2]] == [None, None] and m.transform([X1, X2]).shape == (160, 12)
    s = ShallowFusionELM(n_hidden=12, n_layers=0, random_state=0).fit([X1, X2], y)
    assert s.transform([X1, X2]).shape == (160, 20)


def test_autoencoder_standalone_api():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((40, 8))
    ae = ELMAutoEncoder(n_hidden=8, random_state=0).fit(X)
    assert ae.W_.shape == (8, 8) and ae.beta_.shape == (8, 8)
    with pytest.raises(ValueError, match="procrustes"):
        ELMAutoEncoder(n_hidden=5, solver="procrustes", random_state=0).fit(X)
    r = ELMAutoEncoder(n_hidden=8, solver="ridge", random_state=0).fit(X)
    assert r.solver_ == "ridge"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ELMAutoEncoder(n_hidden=8, random_state=0, dtype="float64").fit(X)


def test_per_layer_lambdas_and_moore_penrose_readout():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((50, 6))
    stack = ELMAEStack(layer_sizes=(10, 8), lam=[0.5, None], random_state=0, dtype="float64").fit(X)
    assert [l.lam for l in stack.layers_] == [0.5, None]
    assert [l.solve_info_.path for l in stack.layers_] == ["primal", "pinv"]
    with pytest.raises(ValueError, match="2 layers"):
        ELMAEStack(layer_sizes=(10, 8), lam=[1.0], random_state=0).fit(X)
    X1, _X2, y = _data(n=60)
    m = ELMClassifier(n_hidden=30, lam=None, random_state=0, dtype="float64").fit(X1, y)
    assert m.readout_.solve_info_.path == "pinv"
    H = m.transform(X1)
    np.testing.assert_allclose(m.readout_.coef_, np.linalg.pinv(H) @ np.eye(2)[y], rtol=1e-7, atol=1e-9)
