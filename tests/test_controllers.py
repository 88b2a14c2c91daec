import numpy as np
import pytest

from lccfw.controllers.base import Controller
from lccfw.controllers.linear import LinearLayer
from lccfw.controllers.mlp import MLPLayer, MLPOptions
from lccfw.controllers.pid import PIDLayer, PIDOptions
from lccfw.core.exceptions import ShapeError


def test_pid_layer_computes_equation_9_step_by_step():
    pid = PIDLayer(2)
    pid.set_params([0.7, 0.1, 0.05, 0.3, 0.2, 0.01])
    errors = np.array([[1.0, -0.5], [0.6, -0.2], [0.1, 0.3]])
    total = np.zeros(2)
    prev = errors[0]
    for e in errors:
        total += e
        expected = np.array([0.7, 0.3]) * e + np.array([0.1, 0.2]) * (e - prev) + np.array([0.05, 0.01]) * total
        np.testing.assert_allclose(pid(e), expected, rtol=0, atol=1e-15)
        prev = e


def test_pid_first_step_has_no_derivative_kick_and_reset_clears_state():
    pid = PIDLayer(1)
    pid.set_params([0.0, 1.0, 1.0])
    assert pid(np.array([2.0]))[0] == pytest.approx(2.0)  # only the integral term
    assert pid(np.array([3.0]))[0] == pytest.approx(1.0 + 5.0)
    pid.reset()
    assert pid(np.array([2.0]))[0] == pytest.approx(2.0)


def test_pid_named_views_write_the_flat_parameters():
    pid = PIDLayer(3, PIDOptions(initial_gains=(0.5, 0.0, 0.0)))
    np.testing.assert_array_equal(pid.params, [0.5, 0, 0] * 3)
    pid.views()["kp"][1] = 2.0
    pid.views()["gains"][2, 2] = 0.25
    np.testing.assert_array_equal(pid.params, [0.5, 0, 0, 2.0, 0, 0, 0.5, 0, 0.25])


def test_linear_layer_starts_at_identity_and_mixes_with_w():
    layer = LinearLayer(3)
    np.testing.assert_array_equal(layer.views()["W"], np.eye(3))
    w = np.array([[0.66, -0.36, -0.19], [-0.05, 1.03, -0.07], [0.03, 0.15, 0.96]])
    layer.set_params(w.ravel())
    u = np.array([0.2, -1.0, 0.5])
    np.testing.assert_allclose(layer(u), w @ u)
    assert layer(u)[0] == pytest.approx(0.66 * 0.2 + 0.36 * 1.0 - 0.19 * 0.5)


def test_linear_layer_rejects_w_of_wrong_shape():
    with pytest.raises(ShapeError, match=r"linear layer with n=3 takes 9 parameters, got shape \(4,\)"):
        LinearLayer(3).set_params(np.zeros(4))


def test_controller_stack_applies_pid_then_w():
    pid = PIDLayer(2)
    pid.set_params([1.0, 0, 0, 2.0, 0, 0])
    lin = LinearLayer(2)
    lin.set_params([0.0, 1.0, 1.0, 0.0])  # swap
    ctrl = Controller([pid, lin])
    np.testing.assert_allclose(ctrl(np.array([0.5, 0.25])), [0.5, 0.5])
    assert ctrl.describe()["layer2"]["W"] == [[0.0, 1.0], [1.0, 0.0]]


def test_controller_rejects_layers_that_do_not_chain():
    with pytest.raises(ShapeError, match="layer sizes do not chain"):
        Controller([PIDLayer(3), LinearLayer(2)])


def test_controller_flat_parameters_split_into_the_layers_and_views_are_named():
    ctrl = Controller([PIDLayer(2), LinearLayer(2)])
    assert ctrl.params.size == 6 + 4
    flat = np.arange(10, dtype=float)
    ctrl.set_params(flat)
    np.testing.assert_array_equal(ctrl.layers[0].params, flat[:6])
    np.testing.assert_array_equal(ctrl.views()["layer2.W"], [[6.0, 7.0], [8.0, 9.0]])
    np.testing.assert_array_equal(ctrl.views()["layer1.ki"], [2.0, 5.0])
    with pytest.raises(ShapeError, match=r"controller takes 10 parameters \(6 \+ 4\), got shape \(9,\)"):
        ctrl.set_params(np.zeros(9))


def test_pid_and_linear_layers_reject_an_input_of_the_wrong_length():
    # a one-joint PID would otherwise broadcast a 3-vector silently
    with pytest.raises(ShapeError, match=r"pid layer with n=1 takes an input of shape \(1,\), got shape \(3,\)"):
        PIDLayer(1)(np.zeros(3))
    with pytest.raises(ShapeError, match=r"linear layer with n=3 takes an input of shape \(3,\), got shape \(2,\)"):
        LinearLayer(3)(np.zeros(2))


def test_mlp_layer_starts_exactly_at_v_equals_u():
    layer = MLPLayer(3)
    views = layer.views()
    assert {k: v.shape for k, v in views.items()} == {"W1": (8, 3), "b1": (8,), "W2": (3, 8), "b2": (3,)}
    assert layer.n_params == 8 * 3 + 8 + 3 * 8 + 3
    assert not views["W2"].any() and not views["b2"].any() and not views["b1"].any() and views["W1"].all()
    for u in np.random.default_rng(0).normal(0, 3.0, size=(50, 3)):
        assert np.array_equal(layer(u), u)
    np.testing.assert_array_equal(layer.jacobian(), np.eye(3))


def test_mlp_layer_computes_the_residual_tanh_network():
    layer = MLPLayer(2, MLPOptions(width=3, input_scale=2.0))
    rng = np.random.default_rng(1)
    w1, b1, w2, b2 = rng.normal(size=(3, 2)), rng.normal(size=3), rng.normal(size=(2, 3)), rng.normal(size=2)
    layer.set_params(np.concatenate([w1.ravel(), b1, w2.ravel(), b2]))
    u = np.array([0.7, -1.3])
    np.testing.assert_allclose(layer(u), u + w2 @ np.tanh(w1 @ (u / 2.0) + b1) + b2, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(layer.views()["W2"], w2)


def test_mlp_initial_w1_is_deterministic_from_init_seed():
    a, b = MLPLayer(3), MLPLayer(3)
    np.testing.assert_array_equal(a.params, b.params)
    expected = np.random.default_rng(0).normal(0.0, 1 / np.sqrt(3), size=(8, 3))
    np.testing.assert_array_equal(a.views()["W1"], expected)
    other = MLPLayer(3, MLPOptions(init_seed=1))
    assert not np.array_equal(other.views()["W1"], a.views()["W1"])
    assert np.array_equal(other(np.ones(3)), np.ones(3))  # still v = u


def test_mlp_jacobian_matches_finite_differences():
    layer = MLPLayer(3, MLPOptions(width=5, input_scale=1.5))
    layer.set_params(np.random.default_rng(2).normal(0, 0.5, size=layer.n_params))
    u, h = np.array([0.3, -0.8, 1.1]), 1e-6
    numeric = np.column_stack([(layer(u + h * e) - layer(u - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(layer.jacobian(u), numeric, rtol=1e-7, atol=1e-8)
