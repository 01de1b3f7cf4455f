"""Armature-controlled DC motor with gearbox (Melchiorri, *Control of robot manipulators*,
slides 8-15, "Decentralized control" and "Presence of a payload").

The seed's joint model, in its symbols:

* armature (slide 8):      v_A = R_A i_A + L_A di_A/dt + v_M
* electro-mechanical:      tau_m = k_t i_A
* rotor (slide 9):         I dw_m/dt = tau_m - b w_m
* back e.m.f.:             v_M = k_v w_m          (k_v = k_t numerically in SI units)
* drive unit (slide 13):   v_A = G_v v_c          (v_c the amplifier command)
* gearbox (slide 14):      K_r q = theta_m,  tau = K_r tau_m  (power balance)
* payload (slide 15):      a link-side inertia I_c and friction b_c reflect to the motor as
                           I_T = I + I_c / K_r^2,   b_T = b + b_c / K_r^2.

Everything below uses the reflected I_T, b_T (with I_c = b_c = 0 they are I, b).  A further
link-side torque ``load_torque`` (the disturbance d of slide 6: gravity, coupling, contact)
enters the rotor equation divided by K_r:

    I_T dw_m/dt = k_t i_A - b_T w_m - tau_load / K_r,        theta_m' = w_m.

Two drive modes:

* ``"voltage"`` - voltage amplifier, state x = [theta_m, w_m, i_A], with the armature equation
  L_A di_A/dt = G_v v_c - R_A i_A - k_v w_m;
* ``"current"`` - ideal current (torque) amplifier, i_A = G_i v_c instantly, state
  x = [theta_m, w_m]: the electrical pole is gone and the motor is a torque source.  This mode
  is the standard idealisation of a current-loop drive; the seed itself only writes the voltage
  mode.

Poles (slide 12, voltage mode):  the velocity transfer function

    W_m(s)/V_c(s) = G_v k_t / ((b_T + s I_T)(R_A + s L_A) + k_t k_v)

has the roots of  L_A I_T s^2 + (R_A I_T + L_A b_T) s + (R_A b_T + k_t k_v); with b ~ 0 the seed
writes them p_1,2 = (-R_A I +- sqrt((R_A I)^2 - 4 L_A I k_t k_v)) / (2 L_A I), and, when
L_A << R_A^2 I / (k_t k_v) (i.e. T_e << T_m), p_1 ~ -1/T_m (electromechanical) and
p_2 ~ -1/T_e (electrical) with

    T_m = R_A I / (k_t k_v)  (mechanical time constant),   T_e = L_A / R_A  (electrical).

The steady-state velocity gain is G_v k_t / (R_A b_T + k_t k_v), i.e. k_m = 1/k_v per volt for
b = 0 and G_v = 1 (slide 13).  (The extraction of slide 12 prints the gain of
(1 + sT_m)(1 + sT_e) as 1/k_t; the algebra on the same slide gives 1/k_v, which is what slide 13
calls k_m; the two agree numerically in SI units.)

Coupling to a rigid-body plant.  Two clean ways, both served by :func:`motor_derivative`:

1. *Load as an input* (independent-joint view, slides 6-8): integrate the motor state with the
   link-side torque the load demands (e.g. a plant's inverse dynamics, or a disturbance) as
   ``load_torque``; the joint angle is q = theta_m / K_r.
2. *Rigid transmission* (one state for motor and link): with theta_m = K_r q, w_m = K_r q', the
   link obeys

       (M(q) + K_r^2 I) q'' + C(q, q') q' + g(q) + f(q') = tau_joint,
       tau_joint = K_r (k_t i_A - b w_m),

   i.e. the rotor inertia is the joint armature K_r^2 I (:func:`joint_armature`, added to the
   diagonal of M) and ``tau_joint`` - returned by :func:`motor_derivative` - is the torque the
   gearbox delivers to the link beyond accelerating the rotor.  The current obeys the third
   entry of the returned state derivative (voltage mode).  Leave I_c = b_c = 0 here: the plant
   already models the link.

Defaults are the DC motor of the *Control Tutorials for MATLAB and Simulink* (University of
Michigan, "DC Motor Position: System Modeling"): J = 3.2284e-6 kg m^2, b = 3.5077e-6 N m s,
K = k_t = k_v = 0.0274 (N m/A, V s/rad), R = 4 ohm, L = 2.75e-6 H; so T_m = 17.2 ms and
T_e = 0.69 us.  The seed gives no numeric motor.  G_v = G_i = 1 (the command is the armature
voltage, or current in amperes) and K_r = 100, a typical harmonic-drive ratio (Melchiorri:
"K_r >> 1").
"""
from __future__ import annotations


import jax
import jax.numpy as jnp

from robjax._checks import as_float_array, check_vector, require_finite, require_positive
from robjax._pytree import pytree_dataclass

_MODES = ("voltage", "current")
_FIELDS = ["RA", "LA", "kt", "kv", "I", "b", "Gv", "Gi", "Kr", "Ic", "bc"]


@pytree_dataclass
class DCMotor:
    """DC motor + gearbox parameters (SI units, all pytree leaves; see the module docstring).

    RA [ohm], LA [H]: armature resistance and inductance; kt [N m/A]: torque constant;
    kv [V s/rad]: back-e.m.f. constant; I [kg m^2], b [N m s/rad]: rotor inertia and friction
    (motor side); Gv [V/V]: voltage-amplifier gain; Gi [A/V]: current-amplifier gain;
    Kr: reduction ratio (theta_m = Kr q); Ic [kg m^2], bc [N m s/rad]: payload inertia and
    friction on the link side.
    """

    RA: jax.Array
    LA: jax.Array
    kt: jax.Array
    kv: jax.Array
    I: jax.Array  # noqa: E741 - the seed's symbol
    b: jax.Array
    Gv: jax.Array
    Gi: jax.Array
    Kr: jax.Array
    Ic: jax.Array
    bc: jax.Array

    @property
    def I_T(self):
        """Total inertia seen by the rotor, I + Ic / Kr^2 (slide 15)."""
        return self.I + self.Ic / self.Kr**2

    @property
    def b_T(self):
        """Total friction seen by the rotor, b + bc / Kr^2 (slide 15)."""
        return self.b + self.bc / self.Kr**2


def dc_motor(RA=4.0, LA=2.75e-6, kt=0.0274, kv=None, I=3.2284e-6, b=3.5077e-6,  # noqa: E741
             Gv=1.0, Gi=1.0, Kr=100.0, Ic=0.0, bc=0.0) -> DCMotor:
    """A :class:`DCMotor`; ``kv`` defaults to ``kt`` (equal in SI units, slide 9).

    Defaults: the CTMS position-tutorial motor (module docstring), Kr = 100, no payload.
    Raises ``ValueError`` naming the argument for non-positive RA, LA, kt, kv, I, Gv, Gi, Kr
    or negative b, Ic, bc (when the values are concrete; under ``vmap``/``jit`` the checks are
    skipped).  A batch of motors is ``jax.vmap(lambda r: dc_motor(RA=r))(RAs)``.

    >>> m = dc_motor()
    >>> [float(t) for t in time_constants(m)]  # doctest: +SKIP
    [0.0172..., 6.875e-07]
    """
    kv = kt if kv is None else kv
    vals = dict(RA=RA, LA=LA, kt=kt, kv=kv, I=I, b=b, Gv=Gv, Gi=Gi, Kr=Kr, Ic=Ic, bc=bc)
    vals = {k: as_float_array(k, v, ()) for k, v in vals.items()}
    for k, v in vals.items():
        require_finite(k, v)
        require_positive(k, v, strict=k not in ("b", "Ic", "bc"))
    return DCMotor(**vals)


def _check_mode(mode):
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")


def time_constants(motor: DCMotor):
    """(T_m, T_e) = (R_A I_T / (k_t k_v), L_A / R_A): mechanical and electrical time constants."""
    return motor.RA * motor.I_T / (motor.kt * motor.kv), motor.LA / motor.RA


def joint_armature(motor: DCMotor):
    """K_r^2 I: the rotor inertia reflected to the joint, to add to the plant's M(q) diagonal."""
    return motor.Kr**2 * motor.I


def state_space(motor: DCMotor, mode: str = "voltage"):
    """(A, B, C, D) of x' = A x + B u, y = C x + D u.

    State x = [theta_m, w_m, i_A] (voltage) or [theta_m, w_m] (current); input
    u = [v_c, tau_load] (amplifier command, link-side load torque); output y = [theta_m, w_m].

    Voltage mode::

        A = [[0, 1, 0], [0, -b_T/I_T, k_t/I_T], [0, -k_v/L_A, -R_A/L_A]]
        B = [[0, 0], [0, -1/(K_r I_T)], [G_v/L_A, 0]]

    Current mode::

        A = [[0, 1], [0, -b_T/I_T]],  B = [[0, 0], [G_i k_t/I_T, -1/(K_r I_T)]]
    """
    _check_mode(mode)
    m = motor
    IT, bT = m.I_T, m.b_T
    z = jnp.zeros_like(IT)
    one = jnp.ones_like(IT)
    if mode == "voltage":
        A = jnp.array([[z, one, z],
                       [z, -bT / IT, m.kt / IT],
                       [z, -m.kv / m.LA, -m.RA / m.LA]])
        B = jnp.array([[z, z], [z, -1.0 / (m.Kr * IT)], [m.Gv / m.LA, z]])
        C = jnp.array([[one, z, z], [z, one, z]])
    else:
        A = jnp.array([[z, one], [z, -bT / IT]])
        B = jnp.array([[z, z], [m.Gi * m.kt / IT, -1.0 / (m.Kr * IT)]])
        C = jnp.array([[one, z], [z, one]])
    D = jnp.zeros((2, 2), dtype=A.dtype)
    return A, B, C, D


def motor_derivative(motor: DCMotor, state, command, load_torque=0.0, mode: str = "voltage"):
    """Right-hand side of the motor ODE and the joint torque, ``(state_dot, tau_joint)``.

    ``state`` is [theta_m, w_m, i_A] (voltage) or [theta_m, w_m] (current)::

        theta_m' = w_m
        I_T w_m' = k_t i_A - b_T w_m - tau_load / K_r
        L_A i_A' = G_v v_c - R_A i_A - k_v w_m        (voltage; current mode: i_A = G_i v_c)

    ``tau_joint = K_r (k_t i_A - b w_m)`` is the link-side torque of the rigid-transmission
    coupling (module docstring): use it as the plant's input with ``joint_armature(motor)``
    added to M(q), and w_m = K_r q'.  Pure: jit/vmap/grad apply.
    """
    _check_mode(mode)
    n = 3 if mode == "voltage" else 2
    x = check_vector("state", state, n)
    command = jnp.asarray(command, dtype=x.dtype)
    load_torque = jnp.asarray(load_torque, dtype=x.dtype)
    m = motor
    w = x[1]
    i_a = x[2] if mode == "voltage" else m.Gi * command
    wdot = (m.kt * i_a - m.b_T * w - load_torque / m.Kr) / m.I_T
    if mode == "voltage":
        idot = (m.Gv * command - m.RA * i_a - m.kv * w) / m.LA
        xdot = jnp.stack([w, wdot, idot])
    else:
        xdot = jnp.stack([w, wdot])
    tau_joint = m.Kr * (m.kt * i_a - m.b * w)
    return xdot, tau_joint


def poles(motor: DCMotor, mode: str = "voltage", approximate: bool = False):
    """Poles of the velocity dynamics W_m(s)/V_c(s) (slide 12); A also has the pole s = 0.

    Voltage mode, exact (complex array [p_1, p_2], p_1 the electromechanical pole): the roots
    of L_A I_T s^2 + (R_A I_T + L_A b_T) s + (R_A b_T + k_t k_v), which for b_T = 0 are the
    seed's p_1,2 = (-R_A I +- sqrt((R_A I)^2 - 4 L_A I k_t k_v)) / (2 L_A I).  They are computed
    in the cancellation-free form q = -(beta + sqrt(beta^2 - 4 alpha gamma))/2,
    p_2 = q / alpha, p_1 = gamma / q, so the slow pole keeps full precision in float32 even
    when T_e / T_m ~ 1e-5.

    Voltage mode, ``approximate=True`` (real array): the seed's p_1 ~ -1/T_m, p_2 ~ -1/T_e,
    valid for T_e << T_m and b ~ 0; the relative error of each is about
    T_e/T_m + R_A b_T/(k_t k_v) (the series of the exact roots in eps = T_e/T_m is
    1 + eps + 2 eps^2 + ...).

    Current mode (real array [p]): the single mechanical pole -b_T / I_T.
    """
    _check_mode(mode)
    m = motor
    if mode == "current":
        return jnp.stack([-m.b_T / m.I_T])
    if approximate:
        Tm, Te = time_constants(m)
        return jnp.stack([-1.0 / Tm, -1.0 / Te])
    alpha = m.LA * m.I_T
    beta = m.RA * m.I_T + m.LA * m.b_T
    gamma = m.RA * m.b_T + m.kt * m.kv
    cdtype = jnp.result_type(beta.dtype, jnp.complex64)
    disc = (beta * beta - 4.0 * alpha * gamma).astype(cdtype)
    q = -0.5 * (beta + jnp.sqrt(disc))  # Re sqrt >= 0 and beta > 0: no cancellation
    return jnp.stack([gamma / q, q / alpha])


def transfer_function(motor: DCMotor, mode: str = "voltage", output: str = "velocity",
                      input: str = "command", neglect_inductance: bool = False):  # noqa: A002
    """(num, den): polynomial coefficients in s, highest power first (``numpy.polyval`` order).

    ``output`` "velocity" (W_m) or "position" (Theta_m = W_m / s); ``input`` "command" (v_c)
    or "load" (link-side tau_load).  Voltage mode, with Delta(s) = (b_T + s I_T)(R_A + s L_A)
    + k_t k_v::

        W_m / V_c = G_v k_t / Delta(s),        W_m / T_load = -(R_A + s L_A) / (K_r Delta(s))

    ``neglect_inductance=True`` sets L_A = 0 (the seed's simplified scheme, slide 13):
    Theta_m / V_c = G_v k_m / (s (1 + s T_m)) with k_m = 1/k_v when b = 0.  Current mode::

        W_m / V_c = G_i k_t / (b_T + s I_T),   W_m / T_load = -1 / (K_r (b_T + s I_T)).
    """
    _check_mode(mode)
    if output not in ("velocity", "position"):
        raise ValueError(f"output must be 'velocity' or 'position', got {output!r}")
    if input not in ("command", "load"):
        raise ValueError(f"input must be 'command' or 'load', got {input!r}")
    m = motor
    IT, bT = m.I_T, m.b_T
    if mode == "voltage":
        LA = jnp.zeros_like(m.LA) if neglect_inductance else m.LA
        den = jnp.stack([LA * IT, m.RA * IT + LA * bT, m.RA * bT + m.kt * m.kv])
        if input == "command":
            num = jnp.stack([m.Gv * m.kt])
        else:
            num = jnp.stack([-LA / m.Kr, -m.RA / m.Kr])
        if neglect_inductance:  # drop the vanishing leading coefficients
            den = den[1:]
            num = num[-1:]
    else:
        den = jnp.stack([IT, bT])
        num = jnp.stack([m.Gi * m.kt]) if input == "command" else jnp.stack([-1.0 / m.Kr])
    if output == "position":
        den = jnp.concatenate([den, jnp.zeros_like(den[:1])])
    return num, den
