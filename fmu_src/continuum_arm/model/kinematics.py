"""Section and arm kinematics: curve-parametric HTM (Appendix A.1), modal HTM (Appendix A.2), Eq. 2 and 57.

Frames: the slice frame of section i at xi is prod_{k<i} (T_k(1) T_k^J) T_i(xi), and
section tip i is the origin of prod_{k<=i} (T_k(1) T_k^J), the base of section i + 1.
"""
from __future__ import annotations

import numpy as np

from ..tables.cache import ModalTables
from .parameters import ArmParameters

SQRT3 = np.sqrt(3.0)


def section_map(r: float, L0: float) -> tuple[np.ndarray, np.ndarray]:
    """(B, c) with w = B q_i + c = (phi cos theta, phi sin theta, lambda phi) (Appendix A.1).

    u = -A2 / (3 r), v = -A3 / (sqrt(3) r), s = A4 / 3 with A2 = 2 l1 - l2 - l3, A3 = l2 - l3,
    A4 = 3 L0 + l1 + l2 + l3 (Appendix A.2).
    """
    B = np.array([
        [-2.0 / (3 * r), 1.0 / (3 * r), 1.0 / (3 * r)],
        [0.0, -1.0 / (SQRT3 * r), 1.0 / (SQRT3 * r)],
        [1.0 / 3, 1.0 / 3, 1.0 / 3],
    ])
    return B, np.array([0.0, 0.0, L0])


def curve_parameters(q_i, r: float, L0: float) -> tuple[float, float, float]:
    """(lambda, phi, theta) of Appendix A.1: radius of curvature, bending angle, bending-plane angle.

    lambda is inf at the straight pose, where theta is undefined and returned as 0.
    """
    l1, l2, l3 = np.asarray(q_i, dtype=float)
    root = np.sqrt(max(l1**2 + l2**2 + l3**2 - l1 * l2 - l1 * l3 - l2 * l3, 0.0))
    phi = 2 * root / (3 * r)
    if root == 0.0:
        return np.inf, 0.0, 0.0
    lam = (3 * L0 + l1 + l2 + l3) * r / (2 * root)
    theta = np.arctan2(SQRT3 * (l3 - l2), l2 + l3 - 2 * l1)
    return lam, phi, theta


def htm(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The 4x4 homogeneous matrix(es) [[R, p], [0, 1]] for R (..., 3, 3) and p (..., 3)."""
    R, p = np.asarray(R), np.asarray(p)
    T = np.zeros(R.shape[:-2] + (4, 4), dtype=np.result_type(R, p))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def joint_transform(angle: float, offset: float) -> np.ndarray:
    """T^J of Eq. 57: rotation `angle` about the local Z axis and a translation `offset` along it."""
    return htm(_rot_z(angle), np.array([0.0, 0.0, offset]))


def curve_parametric_htm(q_i, xi: float, r: float, L0: float) -> np.ndarray:
    """T^c_i(xi, q_i) = Rz(theta) Px(lambda) Ry(xi phi) Px(-lambda) Rz(theta)^T (Eq. A.1).

    At the straight pose (lambda infinite) it returns the limit: identity rotation and a
    translation xi * lambda phi = xi * (L0 + mean(q_i)) along Z.
    """
    lam, phi, theta = curve_parameters(q_i, r, L0)
    if not np.isfinite(lam):
        return htm(np.eye(3), np.array([0.0, 0.0, xi * (L0 + float(np.mean(q_i)))]))
    Rz = htm(_rot_z(theta), np.zeros(3))
    Px = htm(np.eye(3), np.array([lam, 0.0, 0.0]))
    Ry = htm(_rot_y(xi * phi), np.zeros(3))
    return Rz @ Px @ Ry @ np.linalg.inv(Px) @ Rz.T


def split_sections(q: np.ndarray, n_sections: int) -> np.ndarray:
    """q (..., 3N) as (..., N, 3): row i holds q_i = [l_i1, l_i2, l_i3]."""
    return np.asarray(q).reshape(np.shape(q)[:-1] + (n_sections, 3))


def section_coordinates(params: ArmParameters, q: np.ndarray) -> np.ndarray:
    """w_i = B_i q_i + c_i for every section, (..., N, 3)."""
    qs = split_sections(q, params.n_sections)
    maps = [section_map(sec.r, sec.L0) for sec in params.sections]
    return np.stack([qs[..., i, :] @ B.T + c for i, (B, c) in enumerate(maps)], axis=-2)


def joint_transforms(params: ArmParameters) -> list[np.ndarray]:
    """T^J_i of every section (Eq. 57)."""
    return [joint_transform(sec.joint_angle, sec.joint_offset) for sec in params.sections]


def section_frames(tables: ModalTables, params: ArmParameters, w: np.ndarray, n: int) -> list[np.ndarray]:
    """[T^1, ..., T^n] with T^i = prod_{k<=i} (T_k(1) T_k^J) (Eq. 57), for section coordinates w."""
    joints = joint_transforms(params)
    T = np.broadcast_to(np.eye(4, dtype=w.dtype), w.shape[:-2] + (4, 4))
    frames = []
    for k in range(n):
        R, p = tables.slice_htm(1.0, w[..., k, :])
        T = T @ htm(R, p) @ joints[k]
        frames.append(T)
    return frames


def slice_pose(tables: ModalTables, params: ArmParameters, q, i: int, xi) -> tuple[np.ndarray, np.ndarray]:
    """(Theta, Psi) of the slice at xi of section i (0-based) in the task frame {O} (Eq. 2)."""
    w = section_coordinates(params, q)
    frames = section_frames(tables, params, w, i)
    base = frames[-1] if frames else np.eye(4, dtype=w.dtype)
    R, p = tables.slice_htm(xi, w[..., i, :])
    T = base @ htm(R, p)
    return T[..., :3, :3], T[..., :3, 3]


def tip_positions(tables: ModalTables, params: ArmParameters, q) -> np.ndarray:
    """Section tips (..., N, 3) in {O}: origins of prod_{k<=i} (T_k(1) T_k^J) (Eq. 57)."""
    w = section_coordinates(params, q)
    return np.stack([T[..., :3, 3] for T in section_frames(tables, params, w, params.n_sections)],
                    axis=-2)


def curve_parametric_tip_positions(params: ArmParameters, q) -> np.ndarray:
    """Section tips (N, 3) of the curve-parametric arm (Eq. A.1 chained as Eq. 57), the reference."""
    qs = split_sections(q, params.n_sections)
    T = np.eye(4)
    tips = []
    for sec, q_i, TJ in zip(params.sections, qs, joint_transforms(params)):
        T = T @ curve_parametric_htm(q_i, 1.0, sec.r, sec.L0) @ TJ
        tips.append(T[:3, 3])
    return np.array(tips)
