"""Tests of the pdgrav plugin: lccfw's conformance checks, gravity torques against an independent
computation (the gradient of the potential energy), and an end-to-end run on MuJoCo."""

import numpy as np
import pytest
from lccfw_pdgrav.layer import PDGravityLayer, PDGravityOptions

from lccfw import LayerContext, Observation
from lccfw.com import CenterOfMassModel
from lccfw.controllers.pid import PIDLayer
from lccfw.robot import load_description
from lccfw.testing import check_layer, standing_context

JOINTS = ("back_roll", "left_hip_pitch", "left_knee_pitch")


@pytest.fixture(scope="module")
def description():
    return load_description("humanoid25")


def random_state(description, seed):
    rng = np.random.default_rng(seed)
    lower = np.array([j.lower for j in description.joints])
    upper = np.array([j.upper for j in description.joints])
    q = lower + (upper - lower) * rng.uniform(0.3, 0.7, size=lower.size)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    quat = np.r_[axis * np.sin(0.2), np.cos(0.2)]
    return Observation(0.0, q, np.zeros_like(q), np.array([0.1, 0.2, 0.5]), quat, frozenset())


@pytest.mark.parametrize("n", [1, 3])
def test_pdgrav_follows_the_lccfw_layer_contract(n):
    check_layer(PDGravityLayer, n=n)
    check_layer(PDGravityLayer, n=n, options=PDGravityOptions(initial_gains=(0.8, 0.1, 0.05), nonnegative=False))


def test_gravity_torque_is_the_gradient_of_the_potential_energy(description):
    """g_i = dV/dq_i with V = m g z_com: Pinocchio's CoM (lccfw.com) and central differences."""
    layer = PDGravityLayer(3)
    layer.bind(LayerContext(description, JOINTS))
    com = CenterOfMassModel(description)
    obs = random_state(description, 3)
    tau = layer.gravity_torque(obs)
    h = 1e-6
    numeric = []
    for name in JOINTS:
        k = description.joint_names.index(name)
        dq = np.zeros_like(obs.q)
        dq[k] = h
        up = com.com(obs.base_position, obs.base_quat_xyzw, obs.q + dq)[2]
        down = com.com(obs.base_position, obs.base_quat_xyzw, obs.q - dq)[2]
        numeric.append(com.total_mass * 9.81 * (up - down) / (2 * h))
    np.testing.assert_allclose(tau, numeric, rtol=1e-6, atol=1e-8)
    assert np.all(np.abs(tau) > 1e-3)  # each joint carries a load in this pose


def test_with_kg_zero_it_is_the_pid_layer_with_ki_zero_bit_for_bit(description):
    context = standing_context(3)
    obs = random_state(description, 5)
    pd = PDGravityLayer(3)
    pd.bind(context)
    pid = PIDLayer(3)
    gains = np.array([[0.7, 0.2, 0.0], [0.4, 0.0, 0.0], [1.1, 0.05, 0.0]])
    pd.set_params(gains.ravel())
    pid.set_params(gains.ravel())
    for e in np.random.default_rng(0).normal(size=(20, 3)):
        pd.observe(obs)
        assert np.array_equal(pd(e), pid(e))


def test_kg_adds_the_gravity_torque_to_the_command(description):
    layer = PDGravityLayer(1)
    layer.bind(LayerContext(description, ("back_roll",)))
    layer.set_params([0.5, 0.0, 0.1])
    obs = random_state(description, 7)
    layer.observe(obs)
    (tau,) = layer.gravity_torque(obs)
    assert layer(np.array([0.2]))[0] == pytest.approx(0.5 * 0.2 + 0.1 * tau, abs=1e-15)


def test_it_needs_the_robot_state_and_says_so(description):
    layer = PDGravityLayer(1)
    with pytest.raises(Exception, match=r"needs bind\(LayerContext\)"):
        layer.gravity_torque(random_state(description, 0))
    with pytest.raises(Exception, match=r"call observe\(obs\) before each call"):
        layer(np.zeros(1))


def test_pdgrav_is_registered_through_the_entry_point_and_learns_in_both_stages(monkeypatch):
    monkeypatch.delenv("LCCFW_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    from lccfw import plugins
    from lccfw.config import load_config
    from lccfw.protocol import Experiment, run_protocol

    plugins.reset()
    try:
        reg = plugins.get_registry()
        assert reg.get("controller", "pdgrav").package.startswith("lccfw-pdgrav ")
        overrides = [
            "controller.layer1=pdgrav",
            "task.duration=0.64",
            "protocol.iterations=2",
            "protocol.suspended_joints=['left_hip_pitch']",
        ]
        experiment = Experiment(load_config(None, overrides, cli={"backend.name": "mujoco"}))
        res = run_protocol(experiment)
    finally:
        plugins.reset()
    assert [s.joint for s in res.stage1] == list(JOINTS)
    assert {len(p) for p in res.pid_gains.values()} == {3}
    assert any(p[2] != 0.0 for p in res.pid_gains.values())  # kg was learned
    assert experiment.layer1_views(res.pid_gains["back_roll"])["kg"] == [res.pid_gains["back_roll"][2]]
