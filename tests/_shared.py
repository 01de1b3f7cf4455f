"""Test fixtures shared by several test modules: an RRP arm in modified DH and a PID law with
explicit integral state."""
import jax.numpy as jnp
import numpy as np

from robjax import plants
from robjax.control.protocol import ControlLaw, control_law


def scara_modified():
    """An RRP arm in modified DH (Craig), to exercise prismatic joints and that convention."""
    return plants.serial_chain(
        a=[0.0, 0.4, 0.35], d=[0.3, 0.0, 0.0], alpha=[0.0, 0.0, np.pi], joint_types="RRP",
        convention="modified", mass=[3.0, 2.0, 1.0],
        com=[[0.2, 0.01, 0.0], [0.15, 0.0, 0.02], [0.0, 0.0, -0.1]],
        inertia=[[0.02, 0.03, 0.04, 0.001, 0.0, 0.002], [0.01, 0.02, 0.02, 0.0, 0.001, 0.0],
                 [0.005, 0.005, 0.001, 0.0, 0.0, 0.0]],
        motor_inertia=[1e-4, 1e-4, 1e-4], gear_ratio=[50.0, -40.0, 20.0],
        viscous=[1e-3, 1e-3, 1e-3], coulomb=[[0.1, -0.1], [0.05, -0.08], [0.2, -0.2]],
        payload_mass=0.5, payload_com=[0.0, 0.0, 0.05], name="scara",
    )


@control_law
class _PID(ControlLaw):
    """PID with the integral as explicit state, Euler-integrated every control period dt=1e-3."""

    def init(self, gains, m):
        return jnp.zeros_like(m.q)

    def step(self, gains, s, m, r):
        kp, kd, ki = gains
        e = r.q - m.q
        return kp * e - kd * m.qd + ki * s, s + 1e-3 * e
