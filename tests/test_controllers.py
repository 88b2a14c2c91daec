import numpy as np
import pytest

from lccfw.controller import Controller
from lccfw.controllers.linear import LinearLayer
from lccfw.controllers.pid import PIDLayer, PIDOptions
from lccfw.exceptions import ShapeError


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
