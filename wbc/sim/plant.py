"""The plant interface and pinocchio's forward dynamics as a plant.

A plant is the simulated robot the controller drives: :meth:`Plant.reset` puts
it in a state, :meth:`Plant.step` applies a motor command ``u`` (shape
``(nu,)``, [N m] or [N]) for one period ``dt`` [s] and returns the new state
``(q, qd)`` in pinocchio's configuration and velocity order. ``t`` [s] is the
plant's clock.

:class:`PinocchioPlant` integrates

.. math:: M(q)\\,\\ddot q + h(q, \\dot q) = S^T u - f\\,\\dot q_{act}

with the articulated-body algorithm (ABA) and a semi-implicit Euler step
``qd += dt qdd; q = integrate(q, dt qd)``. Optionally the plant's model is
wrong on purpose (``model_error``) and the joints have viscous friction
``f``; neither touches the controller's robot. A muscle robot's command is its muscle forces ``f``
(:mod:`wbc.muscles`): the joints get ``D f`` with ``f`` clipped to ``[0, f_max]`` (muscles pull only and
saturate). It has no environment: :meth:`PinocchioPlant.external_wrenches` reads zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import InvalidState, ShapeError, check_number, check_range
from wbc.robot import Robot

Array = npt.NDArray[np.float64]


@runtime_checkable
class Plant(Protocol):
    """What the runner needs from a simulator."""

    robot: Robot
    """the robot the plant was built from (its sizes; the plant may hold its own model)"""
    dt: float
    """the integration period [s]: one :meth:`step` advances ``t`` by ``dt``"""

    @property
    def t(self) -> float:
        """The plant's clock [s]; 0 after :meth:`reset`."""
        ...

    def reset(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> None:
        """Put the plant in state ``(q, qd)`` (pinocchio order) at ``t = 0``."""
        ...

    def step(self, u: npt.ArrayLike) -> tuple[Array, Array]:
        """Apply ``u`` (shape ``(nu,)``) for ``dt`` and return the new ``(q, qd)`` (copies).

        A diverged simulation returns a non-finite state; it never raises for that.
        """
        ...


@runtime_checkable
class SensingPlant(Plant, Protocol):
    """A plant that reads external wrenches at frames (what :func:`wbc.sim.run_closed_loop` gives a stack that
    reads them, :attr:`wbc.Controller.sensed_frames`)."""

    def external_wrenches(self, frames: Sequence[str]) -> dict[str, Array]:
        """``{frame: (f [N], tau [N m])}``: the wrench the environment exerted on each frame's body during the
        last step, about the frame's origin, world axes (:mod:`wbc.wrenches`)."""
        ...


def check_command(u: npt.ArrayLike, nu: int) -> Array:
    """``u`` as a float vector of shape ``(nu,)``, or :class:`ShapeError`. Non-finite values pass:
    the plant then diverges and reports it through its state."""
    arr = np.asarray(u, dtype=float)
    if arr.shape != (nu,):
        raise ShapeError(f"the motor command u must have shape ({nu},), got shape {arr.shape}")
    return arr


def perturbed_model(model: pin.Model, model_error: float, seed: int) -> pin.Model:
    """A copy of ``model`` whose every body (the inertia carried by each joint) has its mass and
    rotational inertia scaled by one factor drawn uniformly in ``[1 - model_error, 1 + model_error]``.

    The centre of mass stays where it is. ``model`` itself is not modified.
    """
    error = check_range("model_error (a fraction)", model_error, 0.0, 1.0, high_included=False)
    copy = pin.Model(model)
    if error == 0:
        return copy
    rng = np.random.default_rng(seed)
    for j in range(1, copy.njoints):
        inertia = copy.inertias[j]
        factor = float(rng.uniform(1.0 - error, 1.0 + error))
        copy.inertias[j] = pin.Inertia(inertia.mass * factor, inertia.lever.copy(), inertia.inertia * factor)
    return copy


class PinocchioPlant:
    """Forward dynamics by pinocchio's ABA, semi-implicit Euler at ``dt``.

    Parameters
    ----------
    robot:
        The robot; the plant copies its pinocchio model (``pin.Model(robot.model)``),
        so the controller's model is never modified.
    dt:
        Integration period [s] (default 1 ms, a 1 kHz loop).
    model_error:
        Fraction ``e`` in ``[0, 1)``: each body's mass and rotational inertia are
        scaled by a factor drawn uniformly in ``[1 - e, 1 + e]`` (seeded by ``seed``).
    friction:
        Viscous friction coefficient ``f >= 0`` [N m s/rad or N s/m]: the torque
        ``-f qd`` is added on every actuated joint.
    seed:
        Seed of the model-error draw.
    """

    def __init__(
        self, robot: Robot, dt: float = 1e-3, model_error: float = 0.0, friction: float = 0.0, seed: int = 0
    ) -> None:
        self.robot = robot
        self.dt = check_number("dt (seconds)", dt)
        self.friction = check_number("friction", friction, allow_zero=True)
        self.seed = int(seed)
        self.model: pin.Model = perturbed_model(robot.model, model_error, self.seed)
        """the plant's own pinocchio model (a copy, perturbed when ``model_error > 0``)"""
        self.model_error = float(model_error)
        self.data = self.model.createData()
        self._nu0 = robot.n_unactuated
        self._tau = np.zeros(robot.nv)
        self._k = 0
        self.q: Array = robot.q_rest.copy()
        self.qd: Array = np.zeros(robot.nv)

    def __repr__(self) -> str:
        return (f"PinocchioPlant({self.robot.name!r}, dt={self.dt}, model_error={self.model_error}, "
                f"friction={self.friction}, seed={self.seed})")

    @property
    def t(self) -> float:
        """Time since :meth:`reset` [s], ``k * dt`` after ``k`` steps (no accumulated rounding)."""
        return self._k * self.dt

    def reset(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> None:
        try:
            self.q = self.robot.check_q(q).copy()
            self.qd = self.robot.check_v(qd).copy()
        except InvalidState as exc:
            raise InvalidState(f"plant reset: {exc}") from None
        self._k = 0

    def acceleration(self, q: npt.ArrayLike, qd: npt.ArrayLike, u: npt.ArrayLike) -> Array:
        """``qdd`` of the plant's model (with its friction) in state ``(q, qd)`` under command ``u``."""
        q_ = np.asarray(q, dtype=float)
        qd_ = np.asarray(qd, dtype=float)
        tau = self._tau
        tau[: self._nu0] = 0.0
        command = check_command(u, self.robot.nu)
        muscles = self.robot.muscles
        tau[self._nu0 :] = command if muscles is None else muscles.torques(muscles.pull(command))
        if self.friction:
            tau[self._nu0 :] -= self.friction * qd_[self._nu0 :]
        return np.array(pin.aba(self.model, self.data, q_, qd_, tau))

    def external_wrenches(self, frames: Sequence[str]) -> dict[str, Array]:
        """Zero for every frame (checked): this plant has no environment, no contact, no push."""
        for frame in frames:
            self.robot.frame_id(frame)
        return {frame: np.zeros(6) for frame in frames}

    def step(self, u: npt.ArrayLike) -> tuple[Array, Array]:
        qdd = self.acceleration(self.q, self.qd, u)
        self.qd = self.qd + self.dt * qdd
        self.q = np.asarray(pin.integrate(self.model, self.q, self.dt * self.qd), dtype=float)
        self._k += 1
        return self.q.copy(), self.qd.copy()
