"""An MJX model as a robjax plant: the :mod:`robjax.dynamics` API answered by MuJoCo XLA.

:class:`MjxPlant` wraps an ``mjx.Model`` (a pytree: its JAX arrays are leaves, batchable with
``vmap`` and differentiable; its NumPy arrays are static structure).  Its methods map the
plant protocol onto MuJoCo's pipeline:

* ``mass_matrix(q)``: ``kinematics -> com_pos -> crb`` then ``full_m`` (armature included);
* ``rigid_inverse_dynamics(q, qd, qdd)``: M qdd + ``qfrc_bias`` (``rne``: C qd + g);
* ``gravity(q)``: ``qfrc_bias`` at qd = 0;
* ``friction(qd)``: viscous ``dof_damping * qd``, i.e. ``-qfrc_passive`` (MuJoCo's
  ``frictionloss`` is a constraint, not a function of qd: it is not part of this torque);
* ``inverse_dynamics_mjx`` / ``forward_dynamics_mjx``: ``mjx.inverse`` (``qfrc_inverse``) and
  ``mjx.forward`` with ``qfrc_applied`` (``qacc``), constraints (frictionloss) included;
* ``coriolis``: the protocol's exact Christoffel default (``jacfwd`` of ``mass_matrix``).

So ``robjax.dynamics.mass_matrix(plant, q)``, ``bias``, ``inverse_dynamics``,
``forward_dynamics`` ... and every model-based controller run on an MJX model unchanged.

Precision: MJX computes in the dtype of the model's arrays, so enable ``jax_enable_x64``
*before* :func:`mjx_plant` / :func:`from_mjmodel` (``mjx.put_model``) for float64.

Gradients: with no active constraint (contacts disabled and ``frictionloss = 0``, the
default of :mod:`robjax.mjx.mjcf`) everything here is smooth and reverse mode works through
rollouts.  With ``frictionloss > 0`` the constraint solver runs a ``while_loop``: reverse
mode fails unless ``opt.iterations = 1`` (set ``solver_iterations=1``); use ``jax.jacfwd``
otherwise.  Its force is non-smooth at qd = 0 (stick/slip), so gradients are subgradients.
"""
from __future__ import annotations

import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from robjax.plants.base import Plant
from robjax._pytree import pytree_dataclass, static_field


def _compiled(method=None, *, static_argnames=()):
    """The method compiled with the plant as a pytree argument (one program per model
    structure and argument shapes, cached): called eagerly, MJX's pipeline would dispatch
    op by op, hundreds of small programs (~15 s for one M(q) on a CPU).  Under an outer
    ``jit`` / ``vmap`` / ``grad`` it is traced inline as before."""
    if method is None:
        return functools.partial(_compiled, static_argnames=static_argnames)
    fn = jax.jit(method, static_argnames=static_argnames)

    @functools.wraps(method)
    def call(self, *args, **kwargs):
        return fn(self, *args, **kwargs)
    return call


_INERTIA_PREFIX = "robjax_inertia_"
_MASS_PREFIX = "robjax_mass_"


def _quat_of(R):
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def apply_overrides(model: mujoco.MjModel) -> mujoco.MjModel:
    """Write the exact inertias / masses stored in ``<custom><numeric name="robjax_...">``
    (see :mod:`robjax.mjx.mjcf`) into a compiled model (in place; returned)."""
    for k in range(model.nnumeric):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, k)
        adr, size = model.numeric_adr[k], model.numeric_size[k]
        data = np.array(model.numeric_data[adr:adr + size])
        if name.startswith(_INERTIA_PREFIX):
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name[len(_INERTIA_PREFIX):])
            xx, yy, zz, xy, xz, yz = data
            I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
            if np.any(I - np.diag(np.diag(I))):
                ev, V = np.linalg.eigh(I)
                if np.linalg.det(V) < 0:
                    V[:, 0] = -V[:, 0]
            else:
                ev, V = np.diag(I).copy(), np.eye(3)
            model.body_inertia[b] = ev
            model.body_iquat[b] = _quat_of(V)
        elif name.startswith(_MASS_PREFIX):
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name[len(_MASS_PREFIX):])
            model.body_mass[b] = data[0]
    if model.nnumeric:
        mujoco.mj_setConst(model, mujoco.MjData(model))
    return model


def load_mjcf(path_or_xml) -> mujoco.MjModel:
    """Compile MJCF from a file path or an XML string into a ``mujoco.MjModel``, applying the
    exact robjax inertia overrides if the file has them.  Any user MJCF works; wrap the result
    with :func:`from_mjmodel` (it should have contacts disabled or be contact-free for the
    analytic comparisons and for reverse-mode gradients)."""
    s = os.fspath(path_or_xml) if isinstance(path_or_xml, os.PathLike) else path_or_xml
    if isinstance(s, str) and s.lstrip().startswith("<"):
        model = mujoco.MjModel.from_xml_string(s)
    else:
        model = mujoco.MjModel.from_xml_path(str(s))
    return apply_overrides(model)


@pytree_dataclass
class MjxPlant(Plant):
    """A robjax plant backed by an ``mjx.Model`` (see the module docstring).

    ``model``: the mjx.Model pytree; ``nv``: joints (hinge / slide only, nq = nv);
    ``tool_site``: index of the site named ``tool`` (the tool frame) or -1; ``name``.
    """

    model: mjx.Model
    nv: int = static_field()
    tool_site: int = static_field(default=-1)
    name: str = static_field(default="mjx")

    @property
    def dof(self) -> int:
        return self.nv

    # --------------------------------------------------------------- pipeline
    def data(self, q, qd=None, tau=None):
        """An ``mjx.Data`` at (q, qd) with ``qfrc_applied = tau`` (zeros when omitted)."""
        m = self.model
        dt = m.body_mass.dtype
        d = mjx.make_data(m)
        d = d.replace(qpos=jnp.asarray(q, dt))
        if qd is not None:
            d = d.replace(qvel=jnp.asarray(qd, dt))
        if tau is not None:
            d = d.replace(qfrc_applied=jnp.asarray(tau, dt))
        return d

    def _position(self, q):
        m = self.model
        d = self.data(q)
        d = mjx.kinematics(m, d)
        d = mjx.com_pos(m, d)
        return d

    @_compiled
    def mass_matrix(self, q):
        """M(q) by MuJoCo's composite-rigid-body algorithm (``crb``), armature included."""
        m = self.model
        d = mjx.crb(m, self._position(q))
        return mjx.full_m(m, d)

    @_compiled
    def _bias(self, q, qd):
        """MuJoCo's ``qfrc_bias`` = C(q, qd) qd + g(q) (``rne`` with zero acceleration)."""
        m = self.model
        d = self._position(q).replace(qvel=jnp.asarray(qd, self.model.body_mass.dtype))
        d = mjx.com_vel(m, d)
        d = mjx.rne(m, d)
        return d.qfrc_bias

    @_compiled
    def rigid_inverse_dynamics(self, q, qd, qdd):
        return self.mass_matrix(q) @ qdd + self._bias(q, qd)

    @_compiled
    def gravity(self, q):
        return self._bias(q, jnp.zeros_like(q))

    def friction(self, qd):
        """Viscous joint friction ``dof_damping * qd`` (= -qfrc_passive without springs)."""
        return self.model.dof_damping * qd

    @_compiled
    def potential_energy(self, q):
        """V = -sum_b m_b gravity . x_b (x_b: body centres of mass)."""
        d = self._position(q)
        return -jnp.sum(self.model.body_mass * (d.xipos @ self.model.opt.gravity))

    @_compiled(static_argnames=("frame",))
    def forward_kinematics(self, q, frame: int = -1):
        """Pose (4 x 4) of the tool site (frame -1) or of MuJoCo body ``frame`` (0 = world)."""
        d = self._position(q)
        if frame == -1 and self.tool_site >= 0:
            R, p = d.site_xmat[self.tool_site], d.site_xpos[self.tool_site]
        else:
            b = self.model.nbody - 1 if frame == -1 else frame
            R, p = d.xmat[b], d.xpos[b]
        T = jnp.eye(4, dtype=R.dtype)
        return T.at[:3, :3].set(R).at[:3, 3].set(p)

    # ------------------------------------------------- MuJoCo's own solvers
    @_compiled
    def inverse_dynamics_mjx(self, q, qd, qdd):
        """``mjx.inverse``'s qfrc_inverse = M qdd + qfrc_bias - qfrc_passive - qfrc_constraint."""
        d = self.data(q, qd).replace(qacc=jnp.asarray(qdd, self.model.body_mass.dtype))
        return mjx.inverse(self.model, d).qfrc_inverse

    @_compiled
    def forward_dynamics_mjx(self, q, qd, tau):
        """qdd from ``mjx.forward`` with ``qfrc_applied = tau`` (constraints included)."""
        return mjx.forward(self.model, self.data(q, qd, tau)).qacc


def from_mjmodel(mj_model: mujoco.MjModel, *, name: str | None = None) -> MjxPlant:
    """Wrap a compiled ``mujoco.MjModel`` (hinge / slide joints only) as an :class:`MjxPlant`
    (``mjx.put_model`` with the JAX implementation; float64 when x64 is enabled)."""
    if mj_model.nq != mj_model.nv:
        raise ValueError("MjxPlant supports hinge and slide joints only (nq == nv)")
    tool = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    model = mjx.put_model(mj_model, impl="jax")
    return MjxPlant(model=model, nv=int(mj_model.nv), tool_site=int(tool),
                    name=name or (mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_MODEL, 0) or "mjx"))


def mjx_plant(source, **mjcf_kwargs) -> MjxPlant:
    """An :class:`MjxPlant` from an analytic plant (exported by :func:`robjax.mjx.mjcf.to_mjcf`
    with ``mjcf_kwargs``), an MJCF path or XML string, or a ``mujoco.MjModel``."""
    if isinstance(source, mujoco.MjModel):
        return from_mjmodel(source)
    if isinstance(source, Plant):
        from robjax.mjx.mjcf import to_mjcf

        return from_mjmodel(load_mjcf(to_mjcf(source, **mjcf_kwargs)))
    return from_mjmodel(load_mjcf(source))


def with_options(plant: MjxPlant, *, timestep=None, integrator=None, solver_iterations=None) -> MjxPlant:
    """A copy with MuJoCo options replaced: ``timestep`` (s), ``integrator`` ("euler" or
    "rk4"), ``solver_iterations`` (``opt.iterations``; 1 allows reverse mode with
    frictionloss)."""
    opt = plant.model.opt
    changes = {}
    if timestep is not None:
        changes["timestep"] = jnp.asarray(timestep, opt.timestep.dtype)
    if integrator is not None:
        kinds = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4}
        if integrator not in kinds:
            raise ValueError(f"integrator must be 'euler' or 'rk4', got {integrator!r}")
        changes["integrator"] = mjx.IntegratorType(int(kinds[integrator]))
    if solver_iterations is not None:
        changes["iterations"] = int(solver_iterations)
    return dataclasses.replace(plant, model=plant.model.replace(opt=opt.replace(**changes)))
