"""Kinematics of the 4-R(2-SS) parallel robot (Par4 / Adept Quattro family, METHOD.md section 5).

Four chains: an actuated revolute arm at A_i = R_b u_i whose elbow is
E_i = A_i + L1 (cos t_i u_i - sin t_i e_z), and a parallelogram forearm of two
spherical-spherical rods of length L2 that keeps its sub-platform's orientation;
for position analysis each parallelogram is one equivalent rod from E_i to the
attachment point C_i on the travelling plate.

Travelling plate (the articulated plate of Par4): two sub-platforms side by side
along x, chains pointing to +x on the +x sub-platform. They can slide against
each other along y; the rotation mechanism (a rack on one, a pinion on the
other) turns their relative travel s into the tool yaw theta = rotation_ratio * s.
So the pose (x, y, z, theta) fixes the four attachment points:
C_i = P_plate + (sx_i h, sy_i w + sx_i s/2, 0), P_plate = TCP + tool_offset e_z,
with sx_i, sy_i the signs of u_i's x and y components, h the plate half length
and w the half width. The tool yaw is the only rotation (Schonflies motion).
(A relative travel along x, the other obvious choice, makes every pose with
y = 0 singular: the two chains of a sub-platform then mirror each other and
their difference constrains only y; see docs/robot.md.)

IK is closed form per chain: with D = C_i - A_i, a = 2 L1 (D . u_i),
b = -2 L1 (D . e_z), K = |D|^2 + L1^2 - L2^2, a cos t + b sin t = K, so
t = atan2(b, a) - arccos(K / sqrt(a^2 + b^2)) (the elbow-out branch), reachable
iff K^2 <= a^2 + b^2. FK is numerical (Newton on the four rod-length equations).
All coordinates are in the robot_base frame (z up, base platform at z = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grasp_fce_common.pose import ToolPose
from grasp_fce_robot_sim.robot.robot_config import JointLimits, RobotGeometry

E_Z = np.array([0.0, 0.0, 1.0])


class UnreachableError(ValueError):
    """A pose the robot cannot take; `reason` says why, `chain` which chain (1-4) or 0 for the whole robot."""

    def __init__(self, reason: str, chain: int = 0) -> None:
        super().__init__(reason)
        self.reason = reason
        self.chain = chain


@dataclass(frozen=True)
class IKSolution:
    joints: np.ndarray          # (4,) actuator angles, rad (t_i > 0: arm below horizontal)
    elbows: np.ndarray          # (4, 3)
    attachments: np.ndarray     # (4, 3)


def wrap_grasp_yaw(yaw: float) -> float:
    """A two-finger gripper is symmetric under a half turn: map yaw into [-pi/2, pi/2)."""
    return (yaw + math.pi / 2.0) % math.pi - math.pi / 2.0


class ParallelRobotKinematics:
    """IK (closed form per chain), FK (Newton), workspace and joint-limit checks for one geometry."""

    def __init__(self, geometry: RobotGeometry, limits: JointLimits) -> None:
        self.geometry = geometry
        self.limits = limits
        ang = np.radians(np.asarray(geometry.chain_angles_deg, dtype=float))
        self.u = np.stack([np.cos(ang), np.sin(ang), np.zeros(4)], axis=1)        # (4,3) radial units
        self.sx = np.sign(self.u[:, 0])
        self.sy = np.sign(self.u[:, 1])
        self.actuators = geometry.base_radius * self.u                           # A_i
        self.yaw_limit = geometry.rotation_ratio * limits.plate_travel_max
        self._t_min = math.radians(limits.actuator_min_deg)
        self._t_max = math.radians(limits.actuator_max_deg)
        self._cos_ball = math.cos(math.radians(limits.ball_joint_max_deg))

    # --- geometry of a pose -------------------------------------------------------------------
    def plate_travel(self, yaw: float) -> float:
        """Relative sub-platform travel s that the rotation mechanism turns into `yaw`."""
        return yaw / self.geometry.rotation_ratio

    def attachment_points(self, pose: ToolPose) -> np.ndarray:
        """C_i, the four forearm attachment points on the travelling plate, (4, 3)."""
        g = self.geometry
        plate = pose.position() + g.tool_offset * E_Z
        shift = 0.5 * self.plate_travel(pose.yaw)
        offs = np.stack([self.sx * g.plate_half_length, self.sy * g.plate_half_width + self.sx * shift,
                         np.zeros(4)], axis=1)
        return plate + offs

    def elbow_points(self, joints: np.ndarray) -> np.ndarray:
        """E_i = A_i + L1 (cos t_i u_i - sin t_i e_z), (4, 3)."""
        t = np.asarray(joints, dtype=float).reshape(4, 1)
        return self.actuators + self.geometry.arm_length * (np.cos(t) * self.u - np.sin(t) * E_Z)

    # --- inverse kinematics -------------------------------------------------------------------
    def inverse(self, pose: ToolPose) -> IKSolution:
        """Closed-form IK per chain; raises UnreachableError naming the chain and the violated condition."""
        lim = self.limits
        r = math.hypot(pose.x, pose.y)
        if r > lim.workspace_radius + 1e-12:
            raise UnreachableError(
                f"tool at radius {r:.3f} m outside the workspace cylinder (radius {lim.workspace_radius} m)")
        if not lim.workspace_z_min - 1e-12 <= pose.z <= lim.workspace_z_max + 1e-12:
            raise UnreachableError(
                f"tool z {pose.z:.3f} m outside the workspace [{lim.workspace_z_min}, {lim.workspace_z_max}] m "
                "(robot_base frame)")
        if abs(pose.yaw) > self.yaw_limit + 1e-12:
            raise UnreachableError(
                f"tool yaw {math.degrees(pose.yaw):.1f} deg beyond the rotation mechanism's "
                f"+/-{math.degrees(self.yaw_limit):.1f} deg (plate travel +/-{lim.plate_travel_max} m)")
        g = self.geometry
        c = self.attachment_points(pose)
        joints = np.empty(4)
        for i in range(4):
            d = c[i] - self.actuators[i]
            a = 2.0 * g.arm_length * float(d @ self.u[i])
            b = -2.0 * g.arm_length * float(d @ E_Z)
            k = float(d @ d) + g.arm_length ** 2 - g.forearm_length ** 2
            rho2 = a * a + b * b
            if k * k > rho2:
                raise UnreachableError(
                    f"chain {i + 1}: K^2 > a^2 + b^2 ({k * k:.4g} > {rho2:.4g}): the forearm cannot reach "
                    "the plate from any arm angle", chain=i + 1)
            t = math.atan2(b, a) - math.acos(max(-1.0, min(1.0, k / math.sqrt(rho2))))
            t = math.atan2(math.sin(t), math.cos(t))
            if not self._t_min - 1e-12 <= t <= self._t_max + 1e-12:
                raise UnreachableError(
                    f"chain {i + 1}: actuator angle {math.degrees(t):.1f} deg outside the joint limits "
                    f"[{lim.actuator_min_deg}, {lim.actuator_max_deg}] deg", chain=i + 1)
            joints[i] = t
        elbows = self.elbow_points(joints)
        rods = elbows - c
        cos_ball = rods[:, 2] / g.forearm_length
        for i in range(4):
            if cos_ball[i] < self._cos_ball - 1e-12:
                ang = math.degrees(math.acos(max(-1.0, min(1.0, float(cos_ball[i])))))
                raise UnreachableError(
                    f"chain {i + 1}: forearm {ang:.1f} deg from the plate normal, beyond the spherical joints' "
                    f"{lim.ball_joint_max_deg} deg", chain=i + 1)
        return IKSolution(joints=joints, elbows=elbows, attachments=c)

    def joint_angles(self, pose: ToolPose) -> np.ndarray:
        """The four actuator angles for `pose` (rad); raises UnreachableError."""
        return self.inverse(pose).joints

    def reachable(self, pose: ToolPose) -> str | None:
        """None if the pose can be taken, else the reason it is refused."""
        try:
            self.inverse(pose)
        except UnreachableError as exc:
            return exc.reason
        return None

    # --- forward kinematics -------------------------------------------------------------------
    def forward(self, joints: np.ndarray, guess: ToolPose | None = None, tol: float = 1e-13,
                max_iter: int = 60) -> ToolPose:
        """Numerical FK: Newton on |C_i(x, y, z, s) - E_i|^2 = L2^2 (four equations, four unknowns).

        The unknowns are the plate position and the sub-platform travel s (metres like the rest, so the
        Newton steps are well scaled); yaw = rotation_ratio * s. The rod equations have several
        assemblies; the one returned is the one this robot is in: IK of it gives back `joints` on the
        elbow-out branch. Starts from `guess` (e.g. the previous pose), then from points on the axis
        of the workspace. Raises ValueError when no start converges to that assembly.
        """
        joints = np.asarray(joints, dtype=float)
        lim = self.limits
        starts = [] if guess is None else [guess]
        starts += [ToolPose(0.0, 0.0, float(z), 0.0)
                   for z in np.linspace(lim.workspace_z_max, lim.workspace_z_min, 4)]
        last_error = "no start point"
        for start in starts:
            try:
                pose = self._newton(joints, start, tol, max_iter)
            except ValueError as exc:
                last_error = str(exc)
                continue
            try:
                back = self.joint_angles(pose)
            except UnreachableError as exc:
                last_error = f"converged outside the limits ({exc.reason})"
                continue
            if float(np.max(np.abs(back - joints))) < 1e-8:
                return pose
            last_error = "converged to another assembly mode"
        raise ValueError(f"forward kinematics failed: {last_error}")

    def _newton(self, joints: np.ndarray, start: ToolPose, tol: float, max_iter: int) -> ToolPose:
        g = self.geometry
        elbows = self.elbow_points(joints)
        q = np.array([start.x, start.y, start.z, self.plate_travel(start.yaw)], dtype=float)
        dcds = np.stack([np.zeros(4), self.sx * 0.5, np.zeros(4)], axis=1)

        def residual(qv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            pose = ToolPose(qv[0], qv[1], qv[2], qv[3] * g.rotation_ratio)
            diff = self.attachment_points(pose) - elbows
            return np.einsum("ij,ij->i", diff, diff) - g.forearm_length ** 2, diff

        f, diff = residual(q)
        for _ in range(max_iter):
            jac = np.empty((4, 4))
            jac[:, :3] = 2.0 * diff
            jac[:, 3] = 2.0 * np.einsum("ij,ij->i", diff, dcds)
            try:
                step = np.linalg.solve(jac, -f)
            except np.linalg.LinAlgError:
                raise ValueError("singular Jacobian (the plate is at a singularity)") from None
            norm = float(np.linalg.norm(step))
            if norm > 0.2:                      # trust region: no jumps to a far assembly
                step *= 0.2 / norm
            lam = 1.0
            norm0 = float(np.linalg.norm(f))
            while True:
                q_new = q + lam * step
                f_new, diff_new = residual(q_new)
                if np.linalg.norm(f_new) < norm0 or lam < 1e-4:
                    break
                lam *= 0.5
            q, f, diff = q_new, f_new, diff_new
            if float(np.max(np.abs(f))) < tol or float(np.max(np.abs(lam * step))) < 1e-14:
                break
        if float(np.max(np.abs(f))) > 1e-10:
            raise ValueError(f"did not converge (residual {np.max(np.abs(f)):.2e} m^2)")
        if np.any(diff[:, 2] >= 0.0):
            raise ValueError("converged to an assembly with the plate above an elbow")
        return ToolPose(float(q[0]), float(q[1]), float(q[2]), float(q[3] * g.rotation_ratio))

    # --- workspace ------------------------------------------------------------------------------
    def workspace_grid(self, radius: float | None = None, z_min: float | None = None,
                       z_max: float | None = None, n_xy: int = 9, n_z: int = 5,
                       yaws: tuple[float, ...] = (0.0,)) -> list[ToolPose]:
        """Poses on a grid filling the declared workspace cylinder (defaults: the limits)."""
        radius = self.limits.workspace_radius if radius is None else radius
        z_min = self.limits.workspace_z_min if z_min is None else z_min
        z_max = self.limits.workspace_z_max if z_max is None else z_max
        poses = []
        for z in np.linspace(z_min, z_max, n_z):
            for x in np.linspace(-radius, radius, n_xy):
                for y in np.linspace(-radius, radius, n_xy):
                    if math.hypot(x, y) <= radius + 1e-12:
                        poses.extend(ToolPose(float(x), float(y), float(z), float(yaw)) for yaw in yaws)
        return poses

    # --- frames ---------------------------------------------------------------------------------
    def world_to_base(self, p_world: np.ndarray) -> np.ndarray:
        """world (belt plane z = 0) -> robot_base (at world (0, 0, base_height), axes parallel)."""
        return np.asarray(p_world, dtype=float) - np.array([0.0, 0.0, self.geometry.base_height])

    def base_to_world(self, p_base: np.ndarray) -> np.ndarray:
        return np.asarray(p_base, dtype=float) + np.array([0.0, 0.0, self.geometry.base_height])

    def pose_from_world(self, p_world: np.ndarray, yaw: float = 0.0) -> ToolPose:
        p = self.world_to_base(p_world)
        return ToolPose(float(p[0]), float(p[1]), float(p[2]), float(yaw))
