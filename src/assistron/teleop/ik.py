"""Twist -> joint velocity by differential IK at the tool-centre-point site.

Paper Sec. 4: the joystick measurement ``u`` is "the proposed joint velocity translated from the
instantaneous user's joystick commands via inverse kinematics". Two solvers, same interface:

* ``method="mink"``: one QP per step with :func:`mink.solve_ik` (daqp): a
  :class:`mink.FrameTask` on the site whose target is the current pose advanced by the commanded
  twist over ``dt``, Levenberg-Marquardt ``damping``, joint position limits
  (:class:`mink.ConfigurationLimit`) and joint velocity limits (:class:`mink.VelocityLimit`) as
  hard constraints; every DoF that is not one of the arm joints (fingers, objects' free joints,
  the drawer, ...) is frozen by an exact :class:`mink.DofFreezingTask` constraint.
* ``method="dls"`` (:data:`DEFAULT_IK`): damped least squares on ``mj_jacSite`` (no QP):
  ``qd = J^T (J J^T + damping I)^-1 xi``, then scaled down uniformly if a joint exceeds its
  velocity limit (the direction of the motion is kept). No joint position limits.

Both minimise ``|J qd - xi|^2 + damping |qd|^2`` when no constraint is active, so they agree
away from limits. Twist convention as :mod:`assistron.teleop.mapping`: ``[v, w]``, ``v`` the
velocity of the site origin and ``w`` the angular velocity, both in world (= robot base) axes
(``frame="base"``) or both in the site's own axes (``frame="tcp"``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import mink
import mujoco
import numpy as np

from assistron.core.kinematics import dls, nullspace, site_jacobian
from assistron.core.robot_specs import PANDA
from assistron.errors import ConfigError
from assistron.util.registry import Registry

IKSolver = Literal["mink", "dls"]  # (not methods.Method: the experimental condition)

IK_SOLVERS: Registry[str] = Registry("IK solver")
"""Every twist -> joint velocity solver by name (``--ik``): the :class:`TwistIK` method."""
IK_SOLVERS.add("dls", "_solve_dls", "damped least squares on the site Jacobian")
IK_SOLVERS.add("mink", "_solve_mink", "mink's QP with hard joint limits")
DEFAULT_IK: IKSolver = "dls"
"""The solver every entry point uses unless told otherwise."""
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class IKConfig:
    """Differential-IK settings.

    ``velocity_limits``: rad/s, one per arm joint or a scalar (``None``: unlimited).
    ``damping``: LM damping in mink, ``lambda^2`` in DLS (units of J^T J, i.e. m^2/rad^2).
    ``dt``: control period; mink turns the twist into a pose target ``dt`` ahead (DROID: 15 Hz).
    ``fallback_to_dls``: if the QP is infeasible (e.g. a joint already further outside its range
    than the velocity limit can undo in ``dt``), log a warning and return the DLS solution
    instead of raising :class:`mink.NoSolutionFound`.
    """

    site: str = "tcp"
    frame: Literal["base", "tcp"] = "base"
    dt: float = 1.0 / 15.0
    damping: float = 1e-4
    position_cost: float = 1.0
    orientation_cost: float = 1.0
    velocity_limits: float | Sequence[float] | None = PANDA.velocity_limits
    joint_limits: bool = True
    solver: str = "daqp"
    fallback_to_dls: bool = True
    # DLS only: pull the redundant (null-space) motion toward ``posture`` with this gain (1/s),
    # as teleoperation stacks do (the authors' QP maximises manipulability and damps joint
    # limits); 0 = no pull. Without it the elbow drifts over a long episode into joint limits.
    posture_gain: float = 0.0
    posture: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.frame not in ("base", "tcp"):
            raise ConfigError(f"frame must be 'base' or 'tcp', got {self.frame!r}")
        if not self.dt > 0.0:
            raise ConfigError("dt must be positive")
        if not self.damping >= 0.0:
            raise ConfigError("damping must be >= 0")
        if not self.posture_gain >= 0.0:
            raise ConfigError("posture_gain must be >= 0 (1/s)")
        if self.posture_gain > 0 and self.posture is None:
            raise ConfigError("posture_gain > 0 needs a posture (arm joint positions, rad)")


class TwistIK:
    """Maps a TCP twist to arm joint velocities for any MuJoCo model with the given site.

    ``solve(qpos, twist)`` takes the model's full ``qpos`` (``nq``) or just the arm's joint
    positions (then the other coordinates are ``qpos0``) and returns ``qd`` of shape
    ``(len(joint_names),)`` in rad/s. An exactly zero twist returns exact zeros without solving.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        joint_names: Sequence[str],
        config: IKConfig | None = None,
        method: IKSolver = DEFAULT_IK,
    ) -> None:
        self.model = model
        self.config = cfg = config or IKConfig()
        self.method: IKSolver = method
        IK_SOLVERS.get(method)  # a known solver, or the error lists them
        self.joint_names = tuple(joint_names)
        jids = []
        for name in self.joint_names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise KeyError(f"joint {name!r} not in model")
            hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
            if int(model.jnt_type[jid]) not in (hinge, slide):
                raise ValueError(f"joint {name!r} must be a hinge or slide joint")
            jids.append(jid)
        self.dof_ids = np.array([model.jnt_dofadr[j] for j in jids])
        self.qpos_ids = np.array([model.jnt_qposadr[j] for j in jids])
        self.site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, cfg.site)
        if self.site_id < 0:
            raise KeyError(f"site {cfg.site!r} not in model (add a TCP site between the fingers)")
        n = len(self.joint_names)
        if cfg.velocity_limits is None:
            self.velocity_limits = np.full(n, np.inf)
        else:
            self.velocity_limits = np.broadcast_to(
                np.asarray(cfg.velocity_limits, dtype=float), (n,)
            ).copy()
        if np.any(self.velocity_limits <= 0.0):
            raise ValueError("velocity limits must be positive")
        self._data = mujoco.MjData(model)
        self.fallbacks = 0
        """Number of mink solves that were infeasible and fell back to DLS."""
        if method == "mink":
            self._conf = mink.Configuration(model)
            self._task = mink.FrameTask(
                cfg.site,
                "site",
                position_cost=cfg.position_cost,
                orientation_cost=cfg.orientation_cost,
            )
            limits: list[mink.Limit] = []
            if cfg.joint_limits:
                limits.append(mink.ConfigurationLimit(model))
            finite = np.isfinite(self.velocity_limits)
            if finite.any():
                limits.append(
                    mink.VelocityLimit(
                        model,
                        {
                            nm: float(v)
                            for nm, v, f in zip(
                                self.joint_names, self.velocity_limits, finite, strict=True
                            )
                            if f
                        },
                    )
                )
            self._limits = limits
            other = sorted(set(range(model.nv)) - set(self.dof_ids.tolist()))
            self._constraints = [mink.DofFreezingTask(model, other)] if other else []

    def _full_qpos(self, qpos: np.ndarray) -> np.ndarray:
        q = np.asarray(qpos, dtype=float)
        if q.shape == (self.model.nq,):
            return q
        if q.shape == (len(self.joint_names),):
            full = self.model.qpos0.copy()
            full[self.qpos_ids] = q
            return full
        raise ValueError(
            f"qpos must have shape ({self.model.nq},) or ({len(self.joint_names)},), got {q.shape}"
        )

    def solve(self, qpos: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """Joint velocities (rad/s) realising ``twist`` (m/s, rad/s) at the site."""
        xi = np.asarray(twist, dtype=float)
        if xi.shape != (6,) or not np.all(np.isfinite(xi)):
            raise ValueError(f"twist must be 6 finite numbers, got {twist!r}")
        if not np.any(xi):
            return np.zeros(len(self.joint_names))
        q = self._full_qpos(qpos)
        return getattr(self, IK_SOLVERS.get(self.method))(q, xi)

    def _solve_mink(self, q: np.ndarray, xi: np.ndarray) -> np.ndarray:
        cfg = self.config
        self._conf.update(q)
        pose = self._conf.get_transform_frame_to_world(cfg.site, "site")
        if cfg.frame == "base":
            rt = pose.rotation().as_matrix().T
            body = np.concatenate([rt @ xi[:3], rt @ xi[3:]])
        else:
            body = xi
        # Body twist of a frame = (R^T p_dot, R^T w); the target exp(body*dt) ahead makes mink's
        # error exactly body*dt, and J_r(xi) xi = xi, so unconstrained J_b qd = body.
        self._task.set_target(pose @ mink.SE3.exp(body * cfg.dt))
        try:
            v = mink.solve_ik(
                self._conf,
                [self._task],
                cfg.dt,
                cfg.solver,
                damping=cfg.damping,
                limits=self._limits,
                constraints=self._constraints,
            )
        except mink.NoSolutionFound:
            if not cfg.fallback_to_dls:
                raise
            self.fallbacks += 1
            level = logging.WARNING if self.fallbacks == 1 else logging.DEBUG  # warn once
            _log.log(level, "mink IK infeasible at q=%s; using DLS", q[self.qpos_ids])
            return self._solve_dls(q, xi)
        return np.asarray(v[self.dof_ids], dtype=float)

    def jacobian(self, qpos: np.ndarray) -> np.ndarray:
        """World-aligned (6, n) site Jacobian at ``qpos`` (full or arm-only)."""
        d = self._data
        d.qpos[:] = self._full_qpos(qpos)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        return site_jacobian(self.model, d, self.site_id, self.dof_ids)

    def _solve_dls(self, q: np.ndarray, xi: np.ndarray) -> np.ndarray:
        jac = self.jacobian(q)
        if self.config.frame == "tcp":
            r = self._data.site_xmat[self.site_id].reshape(3, 3)
            xi = np.concatenate([r @ xi[:3], r @ xi[3:]])
        qd = dls(jac, xi, self.config.damping)
        if self.config.posture_gain > 0:
            posture = np.asarray(self.config.posture, dtype=float)
            qd = qd + nullspace(jac, self.config.posture_gain * (posture - q[self.qpos_ids]))
        over = np.max(np.abs(qd) / self.velocity_limits)
        return qd / over if over > 1.0 else qd

    def achieved_twist(self, qpos: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Twist ``J qd`` the joint velocities produce at the site, in ``config.frame`` axes."""
        xi = self.jacobian(qpos) @ np.asarray(qd, dtype=float)
        if self.config.frame == "tcp":
            rt = self._data.site_xmat[self.site_id].reshape(3, 3).T
            xi = np.concatenate([rt @ xi[:3], rt @ xi[3:]])
        return xi


def benchmark_ik(
    model: mujoco.MjModel,
    joint_names: Sequence[str],
    qpos: np.ndarray,
    config: IKConfig | None = None,
    n: int = 300,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """Per-step solve time (ms) and relative twist error ``|J qd - xi| / |xi|`` for both methods.

    Twists are random, at gamepad scale (|v| <= 0.15 m/s, |w| <= 0.6 rad/s). Returns
    ``{method: {"mean_ms", "median_ms", "p95_ms", "cpu_median_ms", "cpu_p95_ms",
    "median_rel_err", "max_rel_err"}}``; wall-clock ``*_ms`` include preemption on a busy
    machine, ``cpu_*`` (process CPU time) do not.
    """
    rng = np.random.default_rng(seed)
    twists = np.concatenate(
        [rng.uniform(-1, 1, (n, 3)) * 0.15 / np.sqrt(3), rng.uniform(-1, 1, (n, 3)) * 0.6 / 3],
        axis=1,
    )
    out: dict[str, dict[str, float]] = {}
    for method in ("mink", "dls"):
        ik = TwistIK(model, joint_names, config, method=method)  # type: ignore[arg-type]
        ik.solve(qpos, twists[0])  # warm-up
        times, cpu, errs = [], [], []
        for xi in twists:
            t0, c0 = time.perf_counter(), time.process_time()
            qd = ik.solve(qpos, xi)
            times.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
            errs.append(np.linalg.norm(ik.achieved_twist(qpos, qd) - xi) / np.linalg.norm(xi))
        ts = np.asarray(times)
        out[method] = {
            "mean_ms": float(ts.mean()),
            "median_ms": float(np.median(ts)),
            "p95_ms": float(np.percentile(ts, 95)),
            "cpu_median_ms": float(np.median(cpu)),
            "cpu_p95_ms": float(np.percentile(cpu, 95)),
            "median_rel_err": float(np.median(errs)),
            "max_rel_err": float(np.max(errs)),
        }
    return out


def main() -> None:  # pragma: no cover - manual benchmark
    """Print :func:`benchmark_ik` on the gymnasium-robotics Panda at its home pose."""
    from assistron.teleop.panda import PANDA_ARM_JOINTS, load_panda, panda_qpos

    model = load_panda()
    res = benchmark_ik(model, PANDA_ARM_JOINTS, panda_qpos(model))
    for method, r in res.items():
        print(method, " ".join(f"{k}={v:.4g}" for k, v in r.items()))


if __name__ == "__main__":  # pragma: no cover
    main()
