"""The differentiable quality loss and gradient tuning of the contraction parameters."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxskel
from jaxskel import InputError, shapes
from jaxskel.tune import MAX_FACTOR, contraction_loss, target


@pytest.fixture(scope="module")
def capsule():
    f = shapes.cylinder()
    return jaxskel.load((f.vertices, f.faces))


def test_loss_is_one_where_nothing_moved_and_drops_after_contraction(capsule):
    t = target(capsule)
    loss0, terms0 = contraction_loss(jnp.asarray(capsule.positions), t)
    # Unmoved points are one half diameter from their targets, and all the area is left.
    assert abs(float(terms0["centring"]) - 1.0) < 0.05
    assert float(terms0["completeness"]) == pytest.approx(1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        y = jaxskel.contract(capsule).normalised
    loss1, terms1 = contraction_loss(y, t)
    assert float(terms1["centring"]) < 0.1 and float(terms1["completeness"]) < 0.05
    assert float(loss1) < 0.2 * float(loss0)


def test_loss_is_differentiable_and_unit_free(capsule):
    t = target(capsule)
    y = jnp.asarray(capsule.positions) * 0.7
    g = jax.grad(lambda y: contraction_loss(y, t)[0])(y)
    assert np.isfinite(np.asarray(g)).all()
    f = shapes.cylinder()
    big = jaxskel.load((f.vertices * 1000.0, f.faces))
    a = contraction_loss(y, t)[0]
    b = contraction_loss(y, target(big))[0]
    # (The SDF's ray casting differs by ~1e-5 relative between the two units.)
    assert float(a) == pytest.approx(float(b), rel=1e-4)


def test_tune_lowers_the_training_loss_within_its_bounds():
    f = shapes.y_shape(resolution=22)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = jaxskel.tune([(f.vertices, f.faces)], steps=2, quiet=True)
    assert fit.final < fit.initial
    assert fit.history[0] == pytest.approx(fit.initial)
    d = jaxskel.ContractionParams()
    for name in ("wl0", "sl", "wh_exponent"):
        ratio = getattr(fit.params, name) / getattr(d, name)
        assert 1 / MAX_FACTOR - 1e-9 <= ratio <= MAX_FACTOR + 1e-9
    assert fit.params.preconditioner == d.preconditioner  # static fields are kept


def test_tune_refuses_bad_requests():
    f = shapes.y_shape(resolution=22)
    src = [(f.vertices, f.faces)]
    with pytest.raises(InputError, match="fields"):
        jaxskel.tune(src, fields=("max_iterations",))
    with pytest.raises(InputError, match="above 0"):
        jaxskel.tune(src, fields=("wc",))
    with pytest.raises(InputError, match="steps"):
        jaxskel.tune(src, steps=0)
    with pytest.raises(InputError, match="no training"):
        jaxskel.tune([])
