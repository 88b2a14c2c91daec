"""Simulation, engine-free: the :class:`~lccfw.sim.robot.Robot` interface every backend
implements, Pinocchio's kinematics of the robot (:mod:`.kinematics`), falls judged from physics
(:mod:`.falls`) and the support polygon (:mod:`.support`), perturbed conditions
(:mod:`.perturbations`) and the rendering interfaces (:mod:`.render`).

Imports only :mod:`lccfw.core`.
"""
