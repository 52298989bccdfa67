"""Spatial vector algebra (seed slide 4; Featherstone, *Rigid Body Dynamics Algorithms*, ch. 2).

Conventions, stated once:
- spatial motion vectors are ``[ω; v]`` and force vectors ``[n; f]``: **angular part first**;
- ``X_b_a`` (a "motion transform") maps motion vectors from frame ``a`` coordinates to frame ``b``
  coordinates; force vectors transform with ``X_b_a^{-T}``, and ``X_b_a^T`` maps forces from ``b``
  back to ``a`` (the step the backward passes take);
- a pose ``(R, p)`` of frame ``b`` in frame ``a`` means ``x_a = R x_b + p``;
- quaternions are ``(x, y, z, w)``, scalar last (the project's free-flyer convention).

Every function works on a leading batch axis: ``r`` of shape ``(..., 3)`` gives ``(..., 3, 3)``.
"""

from __future__ import annotations

import ctypes
import ctypes.util

import numpy as np
from numba import njit


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over the last axis (component by component: numpy's ``np.cross`` is slower)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def skew(r: np.ndarray) -> np.ndarray:
    """The cross-product matrix r~ of the seed: ``skew(r) @ v == np.cross(r, v)``."""
    r = np.asarray(r, dtype=float)
    out = np.zeros(r.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -r[..., 2], r[..., 1]
    out[..., 1, 0], out[..., 1, 2] = r[..., 2], -r[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -r[..., 1], r[..., 0]
    return out


def motion_cross(m: np.ndarray) -> np.ndarray:
    """``crm(m)``: the 6×6 matrix of ``m ×`` acting on motion vectors, ``[[ω~, 0], [v~, ω~]]``."""
    w, v = skew(m[..., :3]), skew(m[..., 3:])
    out = np.zeros(m.shape[:-1] + (6, 6))
    out[..., :3, :3] = w
    out[..., 3:, :3] = v
    out[..., 3:, 3:] = w
    return out


def force_cross(m: np.ndarray) -> np.ndarray:
    """``crf(m) = -crm(m)^T``: the 6×6 matrix of ``m ×*`` acting on force vectors."""
    return -np.swapaxes(motion_cross(m), -1, -2)


def cross_motion(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b = crm(a) b`` for motion vectors: ``[ω_a × ω_b; v_a × ω_b + ω_a × v_b]``."""
    wa, va, wb, vb = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return np.concatenate([cross(wa, wb), cross(va, wb) + cross(wa, vb)], axis=-1)


def cross_force(a: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``a ×* f = crf(a) f`` for a motion a and a force f: ``[ω × n + v × f; ω × f]``."""
    wa, va, n, fl = a[..., :3], a[..., 3:], f[..., :3], f[..., 3:]
    return np.concatenate([cross(wa, n) + cross(va, fl), cross(wa, fl)], axis=-1)


def motion_transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``X_b_a`` for the pose ``(R, p)`` of frame b in frame a (Featherstone's ``plux(Rᵀ, p)``).

    ``X_b_a = [[Rᵀ, 0], [-Rᵀ p~, Rᵀ]]``: moves the reference point from a's origin to b's origin
    (``v_b = v_a + ω × (o_b - o_a)``, the seed's velocity shift) and rotates into b's axes.
    """
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros(np.broadcast_shapes(R.shape[:-2], p.shape[:-1]) + (6, 6))
    out[..., :3, :3] = Rt
    out[..., 3:, 3:] = Rt
    out[..., 3:, :3] = -Rt @ skew(p)
    return out


def parallel_axis(mass, com: np.ndarray) -> np.ndarray:
    """The parallel-axis theorem's term ``m (|c|² 1 - c cᵀ) = -m c~ c~``: ``I_O = I_C + parallel_axis(m, c)``
    moves a rotational inertia from the centre of mass C to a point O with ``c = C - O``. The place
    the theorem is written for arrays, components last (``com (..., 3)`` gives ``(..., 3, 3)``); the
    compiled loops use the same formula at one state, :func:`parallel_axis3` (tested against this)."""
    c = np.asarray(com, dtype=float)
    m = np.asarray(mass, dtype=float)[..., None, None]
    return m * (np.einsum("...i,...i->...", c, c)[..., None, None] * np.eye(3) - c[..., :, None] * c[..., None, :])


def spatial_inertia(mass, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """The seed's spatial inertia about a frame origin O, in that frame's axes.

    ``Î_O = [[I_O, m c~], [m c~ᵀ, m 1]]`` with ``I_O = I_C - m c~ c~`` (:func:`parallel_axis`),
    ``c`` the centre of mass and ``I_C`` the rotational inertia about it, both in O's axes.
    """
    c = skew(com)
    m = np.asarray(mass, dtype=float)[..., None, None]
    out = np.zeros(np.broadcast_shapes(np.shape(com)[:-1], np.shape(inertia_com)[:-2]) + (6, 6))
    out[..., :3, :3] = inertia_com + parallel_axis(mass, com)
    out[..., :3, 3:] = m * c
    out[..., 3:, :3] = m * np.swapaxes(c, -1, -2)
    out[..., 3:, 3:] = m * np.eye(3)
    return out


def inertia_times(mass, h, I_O, m_vec: np.ndarray) -> np.ndarray:
    """``Î_O m`` for the spatial inertia with mass m, first moment ``h = m c`` and rotational
    inertia ``I_O`` about O (the seed's 6×6 product, written out):
    ``[I_O ω + h × v; m v - h × ω]`` for ``m_vec = [ω; v]``."""
    w, v = m_vec[..., :3], m_vec[..., 3:]
    n = np.einsum("...ij,...j->...i", I_O, w) + cross(h, v)
    return np.concatenate([n, np.asarray(mass)[..., None] * v - cross(h, w)], axis=-1)


def fused_inertia(parts) -> tuple[float, np.ndarray, np.ndarray]:
    """``(mass, com, inertia about the com)`` in one frame of rigidly joined parts, given as
    ``(T_frame_part (4×4), mass, com in the part's frame, inertia about that com in the part's axes)``:
    ``m = Σ m_k``, ``c = Σ m_k c_k / m``, ``I_C = Σ R_k I_k R_kᵀ + m_k (|d_k|² 1 - d_k d_kᵀ)`` with
    ``d_k = c_k - c`` (the parallel-axis theorem about the fused com). No mass: zero com."""
    moved = [(m, T[:3, :3] @ c + T[:3, 3], T[:3, :3] @ I @ T[:3, :3].T) for T, m, c, I in parts]
    mass = sum(m for m, _, _ in moved)
    com = sum(m * c for m, c, _ in moved) / mass if mass > 0 else np.zeros(3)
    inertia = sum(I + m * (np.dot(c - com, c - com) * np.eye(3) - np.outer(c - com, c - com)) for m, c, I in moved)
    return float(mass), np.asarray(com, float), np.asarray(inertia, float) if moved else np.zeros((3, 3))


def inertia_parts(I_O: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Invert :func:`spatial_inertia`: ``(mass, com, inertia about the com)`` of a 6×6 ``Î_O``."""
    mass = I_O[..., 5, 5]
    mc = np.stack([I_O[..., 2, 4], I_O[..., 0, 5], I_O[..., 1, 3]], axis=-1)
    com = mc / np.where(mass > 0, mass, 1.0)[..., None]
    return mass, com, I_O[..., :3, :3] - parallel_axis(mass, com)


# ---------------------------------------------------------------- rotations and quaternions (x, y, z, w)


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``R = 1 + sin θ a~ + (1 - cos θ) a~²`` for a unit axis ``a``."""
    a = skew(axis)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * a + (1.0 - c) * (a @ a)


def quat_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 ⊗ q2`` (rotation q2 first, then q1), quaternions (x, y, z, w)."""
    v1, w1 = q1[..., :3], q1[..., 3:]
    v2, w2 = q2[..., :3], q2[..., 3:]
    v = w1 * v2 + w2 * v1 + cross(v1, v2)
    w = w1 * w2 - np.sum(v1 * v2, axis=-1, keepdims=True)
    return np.concatenate([v, w], axis=-1)


def quat_rotate(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotate the vector ``r`` by the unit quaternion ``q``: ``r + 2w (u × r) + 2 u × (u × r)``."""
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * cross(u, r)
    return r + w * t + cross(u, t)


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation by ``angle`` about the unit ``axis``."""
    half = 0.5 * np.asarray(angle)[..., None]
    return np.concatenate([np.sin(half) * axis, np.cos(half)], axis=-1)


def quat_exp(w: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector ``w`` (angle ``|w|`` about ``w/|w|``)."""
    angle = np.linalg.norm(w, axis=-1)
    half = 0.5 * angle
    # sin(|w|/2)/|w| with its Taylor series near zero
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0), 0.5 - angle**2 / 48.0)
    return np.concatenate([k[..., None] * w, np.cos(half)[..., None]], axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector of the unit quaternion ``q`` (the shorter of ``q`` and ``-q``)."""
    q = np.where(q[..., 3:] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return k[..., None] * q[..., :3]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of the unit quaternion ``q`` (x, y, z, w)."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, w ≥ 0 (Shepperd's method, stable branch)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R, axis1=-2, axis2=-1)
    d = np.stack([R[..., 0, 0], R[..., 1, 1], R[..., 2, 2], tr], axis=-1)
    k = np.argmax(d, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # branch k is 4·q_k·(x, y, z, w), with 4·q_k² = 1 + 2 d_k - tr the largest of the four squares
    s = 1.0 + 2.0 * np.take_along_axis(d, k[..., None], -1)[..., 0] - tr
    x_, y_, z_ = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    xy, xz, yz = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1]
    branches = [
        np.stack([s, xy, xz, x_], -1),
        np.stack([xy, s, yz, y_], -1),
        np.stack([xz, yz, s, z_], -1),
        np.stack([x_, y_, z_, s], -1),
    ]
    for i, b in enumerate(branches):
        q = np.where((k == i)[..., None], b, q)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


# ---------------------------------------------------------------- batch-last arrays (the recursions' layout)
#
# The recursions of :mod:`reference.kinematics` and :mod:`reference.dynamics` keep the batch of states
# on the LAST axis and the components just before it: a 3-vector per body is ``(n, 3, B)``, a rotation
# ``(n, 3, 3, B)``, a spatial vector ``(n, 6, B)``. Every elementwise operation then runs over B
# contiguous numbers, and a gather of one tree level is a block copy. The products are einsums, not
# broadcast-and-sum: the broadcast temporary is several MB at B = 1024, and fresh memory is what costs
# (measured: a fresh 2.4 MB product 0.4-0.5 ms, 0.06 ms into a reused buffer; matmul_bl on talos'
# 33 bodies 0.32 ms by einsum, 0.44 ms by broadcasting). The functions below are the ones above in
# that layout (suffix ``_bl``).
#
# Fresh memory is what costs, so the process keeps the memory it frees (:func:`keep_freed_memory`,
# called once on import): glibc's malloc hands arrays above its mmap threshold (128 KB at first,
# a (10, 3, 1024) temporary is 240 KB) to the kernel and back on every call, and every page of
# them is faulted in and zeroed again on the next. With freed memory kept in the heap, the same
# pages serve the next call's temporaries. Measured at B = 1024 on the passes as they were before
# (ms of CPU per call, the least of 15, without / with): panda crba 1.91 / 1.11, rnea 2.25 / 1.45,
# forward dynamics 3.14 / 2.45; talos_reduced crba 10.7 / 6.0, rnea 10.0 / 5.9, forward dynamics
# 19.1 / 14.6. A workspace of named buffers would do the same for the big arrays only, with an
# ``out=`` threaded through every pass (the results must be fresh arrays anyway).

MMAP_THRESHOLD = 32 << 20  # bytes: arrays up to this size come from the heap (glibc's largest on 64 bit)
TRIM_THRESHOLD = 256 << 20  # bytes of freed heap the process keeps before giving memory back


def keep_freed_memory() -> bool:
    """Raise glibc's ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` (``mallopt``) to
    :data:`MMAP_THRESHOLD` / :data:`TRIM_THRESHOLD` for this process, so that freed arrays are reused
    rather than returned to the kernel; False (nothing changed) where the C library is not glibc.
    The same as starting Python with ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` set."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # <malloc.h>
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))


keep_freed_memory()


def cross_bl(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over axis -2 (components), batch last."""
    a0, a1, a2 = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    b0, b1, b2 = b[..., 0, :], b[..., 1, :], b[..., 2, :]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0, :])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1, :])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2, :])
    return out


def rotate_bl(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``R x`` for rotations ``(..., 3, 3, B)`` (or constant ``(..., 3, 3, 1)``) and vectors ``(..., 3, B)``."""
    return np.einsum("...ijb,...jb->...ib", R, x)


def matmul_bl(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``A C`` for 3 × 3 matrices, batch last."""
    return np.einsum("...ijb,...jkb->...ikb", A, C)


def cross_motion_bl(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b = crm(a) b`` for motion vectors ``(..., 6, B)``: ``[ω_a × ω_b; v_a × ω_b + ω_a × v_b]``."""
    wa, va, wb, vb = a[..., :3, :], a[..., 3:, :], b[..., :3, :], b[..., 3:, :]
    return np.concatenate([cross_bl(wa, wb), cross_bl(va, wb) + cross_bl(wa, vb)], axis=-2)


def inertia_times_bl(mass, h: np.ndarray, I_O: np.ndarray, m_vec: np.ndarray) -> np.ndarray:
    """:func:`inertia_times` batch last: ``[I_O ω + h × v; m v - h × ω]``, ``mass (..., 1, 1)``
    (or per state), ``h (..., 3, B)``, ``I_O (..., 3, 3, B)``, ``m_vec (..., 6, B)``."""
    w, v = m_vec[..., :3, :], m_vec[..., 3:, :]
    return np.concatenate([rotate_bl(I_O, w) + cross_bl(h, v), mass * v - cross_bl(h, w)], axis=-2)


# ---------------------------------------------------------------- one state, as tuples (inside the loops)
#
# The passes of :mod:`reference.kinematics` and :mod:`reference.dynamics` are loops compiled by numba
# (``@njit``), innermost over the states. Inside them a 3-vector of one body at one state is a tuple
# (``vec3(p, i, b)``), a 3 × 3 matrix a tuple of its rows: plain values the compiler keeps in
# registers, so the loop over the states runs several states per instruction (SIMD).


@njit(cache=True, error_model="numpy", inline="always")
def vec3(a, i, b, k=0):
    """``a[i, k:k+3, b]`` as a tuple (one body's 3-vector at state b)."""
    return a[i, k, b], a[i, k + 1, b], a[i, k + 2, b]


@njit(cache=True, error_model="numpy", inline="always")
def mat3(A, i, b):
    """``A[i, :, :, b]`` as a tuple of rows."""
    return ((A[i, 0, 0, b], A[i, 0, 1, b], A[i, 0, 2, b]), (A[i, 1, 0, b], A[i, 1, 1, b], A[i, 1, 2, b]),
            (A[i, 2, 0, b], A[i, 2, 1, b], A[i, 2, 2, b]))


@njit(cache=True, error_model="numpy", inline="always")
def rows3(A):
    """The top-left 3 × 3 block of a constant matrix ``A`` (a rotation, a 4 × 4 pose's) as a tuple of rows."""
    return (A[0, 0], A[0, 1], A[0, 2]), (A[1, 0], A[1, 1], A[1, 2]), (A[2, 0], A[2, 1], A[2, 2])


@njit(cache=True, error_model="numpy", inline="always")
def cross3(a, b):
    """``a × b`` of two tuples."""
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@njit(cache=True, error_model="numpy", inline="always")
def rotate3(A, x):
    """``A x`` for a matrix given as rows."""
    return (A[0][0] * x[0] + A[0][1] * x[1] + A[0][2] * x[2], A[1][0] * x[0] + A[1][1] * x[1] + A[1][2] * x[2],
            A[2][0] * x[0] + A[2][1] * x[1] + A[2][2] * x[2])


@njit(cache=True, error_model="numpy", inline="always")
def add3(a, b):
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


@njit(cache=True, error_model="numpy", inline="always")
def quat_to_matrix3(quat):
    """:func:`quat_to_matrix` at one state: the rotation of the unit quaternion (x, y, z, w), as rows."""
    x, y, z, w = quat
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


@njit(cache=True, error_model="numpy", inline="always")
def quat_exp3(w):
    """:func:`quat_exp` at one state (angle ``|w|``, its Taylor series near zero)."""
    angle = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    half = 0.5 * angle
    k = np.sin(half) / angle if angle > 1e-8 else 0.5 - angle * angle / 48.0
    return (k * w[0], k * w[1], k * w[2]), np.cos(half)


@njit(cache=True, error_model="numpy", inline="always")
def quat_rotate3(u, w, r):
    """:func:`quat_rotate` at one state: ``r + 2w (u × r) + 2 u × (u × r)``."""
    t = cross3(u, r)
    t = (2.0 * t[0], 2.0 * t[1], 2.0 * t[2])
    ut = cross3(u, t)
    return r[0] + w * t[0] + ut[0], r[1] + w * t[1] + ut[1], r[2] + w * t[2] + ut[2]


@njit(cache=True, error_model="numpy", inline="always")
def quat_multiply3(u1, w1, u2, w2):
    """:func:`quat_multiply` at one state, quaternions as (vector, scalar)."""
    c = cross3(u1, u2)
    u = (w1 * u2[0] + w2 * u1[0] + c[0], w1 * u2[1] + w2 * u1[1] + c[1], w1 * u2[2] + w2 * u1[2] + c[2])
    return u, w1 * w2 - (u1[0] * u2[0] + u1[1] * u2[1] + u1[2] * u2[2])


@njit(cache=True, error_model="numpy", inline="always")
def parallel_axis3(m, c):
    """:func:`parallel_axis` at one state: ``m (|c|² 1 - c cᵀ)`` as rows."""
    cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
    return ((m * (cc - c[0] * c[0]), -m * c[0] * c[1], -m * c[0] * c[2]),
            (-m * c[1] * c[0], m * (cc - c[1] * c[1]), -m * c[1] * c[2]),
            (-m * c[2] * c[0], -m * c[2] * c[1], m * (cc - c[2] * c[2])))


@njit(cache=True, error_model="numpy", inline="always")
def inertia_times3(m, h, I_O, w, v):
    """:func:`inertia_times` at one state: ``D (ω, v) = (I_O ω + h × v, m v - h × ω)``, two tuples."""
    hw = cross3(h, w)
    return add3(rotate3(I_O, w), cross3(h, v)), (m * v[0] - hw[0], m * v[1] - hw[1], m * v[2] - hw[2])
