"""Frame conventions: AirSim/NED on disk, REP-103/105 on the ROS side. The one place they meet.

Native files keep AirSim's conventions so they are drop-in compatible with the published
dataset: world NED (x forward at the start, y right, z down), body FRD, quaternions w-x-y-z, and
the ground truth of ``camera_info.csv`` is the *left camera* pose.  ROS consumers expect
``map`` FLU (x forward, y left, z up), ``base_link`` FLU and optical frames (x right, y down,
z forward).  NED and FLU differ by a half turn about x (S = diag(1, -1, -1)), so
``R_flu = S R_ned S`` and, for quaternions, ``(w, x, y, z) -> (w, x, -y, -z)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_S = np.diag([1.0, -1.0, -1.0])

#: Rotation from the camera optical frame (x right, y down, z forward) to FLU body axes.
R_FLU_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: Rotation from the optical frame to FRD (AirSim camera/body) axes.
R_FRD_OPTICAL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def quat_normalize(quat_wxyz: np.ndarray) -> np.ndarray:
    """Unit quaternion with w >= 0 (one canonical sign, so round trips compare exactly)."""
    q = np.asarray(quat_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of unit quaternions (..., 4) in w-x-y-z order."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz, dtype=float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, numerically stable)."""
    m = np.asarray(rot, dtype=float)
    flat = m.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, r in enumerate(flat):
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        if tr > 0:
            s = 2.0 * np.sqrt(tr + 1.0)
            q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s,
                 (r[1, 0] - r[0, 1]) / s]
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
            q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s,
                 (r[0, 2] + r[2, 0]) / s]
        elif r[1, 1] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
            q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s,
                 (r[1, 2] + r[2, 1]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
            q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s,
                 0.25 * s]
        out[i] = q
    return quat_normalize(out).reshape(m.shape[:-2] + (4,))


def quat_multiply(a_wxyz: np.ndarray, b_wxyz: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(np.asarray(a_wxyz, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b_wxyz, dtype=float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_ned_to_flu(quat_wxyz: np.ndarray) -> np.ndarray:
    """Orientation of an FRD body in NED -> the same body as FLU in an FLU world."""
    q = np.asarray(quat_wxyz, dtype=float)
    return q * np.array([1.0, 1.0, -1.0, -1.0])


quat_flu_to_ned = quat_ned_to_flu  # the map is its own inverse


def vec_ned_to_flu(vec: np.ndarray) -> np.ndarray:
    """Positions, velocities or offsets: (x, y, z) -> (x, -y, -z)."""
    return np.asarray(vec, dtype=float) * np.array([1.0, -1.0, -1.0])


vec_flu_to_ned = vec_ned_to_flu


@dataclass(frozen=True)
class Pose:
    """A rigid transform ``T_parent_child``: child origin and axes expressed in the parent."""

    position: np.ndarray
    quat_wxyz: np.ndarray

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))

    @property
    def rotation(self) -> np.ndarray:
        return quat_to_matrix(self.quat_wxyz)

    def matrix(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.position
        return out

    @classmethod
    def from_matrix(cls, mat: np.ndarray) -> Pose:
        return cls(np.array(mat[:3, 3], dtype=float), matrix_to_quat(mat[:3, :3]))

    def compose(self, other: Pose) -> Pose:
        """``self * other``: T_a_b * T_b_c = T_a_c."""
        return Pose(self.position + self.rotation @ other.position,
                    quat_normalize(quat_multiply(self.quat_wxyz, other.quat_wxyz)))

    def inverse(self) -> Pose:
        rot_t = self.rotation.T
        q = np.asarray(self.quat_wxyz, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])
        return Pose(-rot_t @ self.position, quat_normalize(q))


def body_ned_to_base_flu(T_ned_body: Pose) -> Pose:  # noqa: N803 - frame-carrying name
    """Car pose in the AirSim world -> ``map`` -> ``base_link`` of REP-103."""
    return Pose(vec_ned_to_flu(T_ned_body.position),
                quat_normalize(quat_ned_to_flu(T_ned_body.quat_wxyz)))


def base_flu_to_body_ned(T_map_base: Pose) -> Pose:  # noqa: N803
    return Pose(vec_flu_to_ned(T_map_base.position),
                quat_normalize(quat_flu_to_ned(T_map_base.quat_wxyz)))


def camera_to_body(T_ned_camera: Pose, mount_ned: np.ndarray) -> Pose:  # noqa: N803
    """Left-camera pose (``camera_info.csv``) -> car pose; camera axes parallel the car's."""
    mount = Pose(np.asarray(mount_ned, dtype=float), np.array([1.0, 0.0, 0.0, 0.0]))
    return T_ned_camera.compose(mount.inverse())


def body_to_camera(T_ned_body: Pose, mount_ned: np.ndarray) -> Pose:  # noqa: N803
    mount = Pose(np.asarray(mount_ned, dtype=float), np.array([1.0, 0.0, 0.0, 0.0]))
    return T_ned_body.compose(mount)


def base_to_optical(mount_ned: np.ndarray) -> Pose:
    """Static ``base_link`` -> ``<camera>_optical_frame`` transform (for TF and CameraInfo)."""
    return Pose(vec_ned_to_flu(mount_ned), matrix_to_quat(R_FLU_OPTICAL))
