"""A planar arm of 2 or 3 rigid links on flexible joints, and its pose-dependent modes (no ROS).

The lumped flexible-joint model of Spong (1987): each joint is a motor inertia B_i
(reflected through its gear) joined to its link by a spring K_i and a damper D_i. The
links are uniform rods in the horizontal plane (no gravity), link i of length l_i and
mass m_i, with its centre at l_i/2 and inertia m_i l_i²/12 about it. Joint angles q are
relative (q_1 from the base, q_i from link i-1); absolute link angles are

    φ = S q,   S lower-triangular ones                                             (1)
    M_abs(φ)_jk = a_jk cos(φ_j - φ_k)                                             (2)
    a_jj = m_j l_j²/3 + (Σ_{i>j} m_i) l_j²,  a_jk = l_j (m_k l_k/2 + (Σ_{i>k} m_i) l_k), j < k

Lagrange's equations of the chain in φ are M_abs φ'' + N(φ) φ'² = S⁻ᵀ τ_s with
N_jk = a_jk sin(φ_j - φ_k); in the joint angles, with M(q) = Sᵀ M_abs S,

    M(q) q'' + Sᵀ N(φ) φ'² = τ_s                                                   (3)
    τ_s = f K (θ - q) + D (θ' - q')     (joint spring and damper; f: stiffness factor)   (4)
    B θ'' = τ_m - τ_s                   (motor side)                                  (5)
    τ_m = K_p (q_r - θ) + K_d (q_r' - θ') + τ_ff + w                                   (6)

with a PD servo on each motor tuned on its own inertia (K_p = B ω_s², K_d = 2 ζ_s B ω_s),
the rigid inverse dynamics of the reference as feed-forward τ_ff = (B + M(q_r)) q_r'' +
Sᵀ N φ_r'², and w the broadband motor-torque noise. Linearised at rest at a pose q,
with x = (q, θ) (the velocity terms of (3) are quadratic and drop out):

    diag(M(q), B) x'' + [[D, -D], [-D, D + K_d]] x' + [[fK, -fK], [-fK, fK + K_p]] x = 0   (7)

whose undamped modes (K_x φ = ω² M_x φ) move with the pose because M(q) does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from cm_base.arrays import FloatArray

# defaults of links 1..3 (a 2-link arm takes the first two)
DEFAULT_LINK_LENGTHS_M = (0.6, 0.5, 0.3)
DEFAULT_LINK_MASSES_KG = (10.0, 6.0, 2.0)
DEFAULT_JOINT_STIFFNESS_NM_PER_RAD = (3.0e4, 1.2e4, 3.0e3)
DEFAULT_JOINT_DAMPING_NMS_PER_RAD = (3.0, 1.0, 0.3)
DEFAULT_MOTOR_INERTIA_KGM2 = (2.0, 0.6, 0.1)
N_LINKS = (2, 3)
PER_JOINT = ('link_lengths_m', 'link_masses_kg', 'joint_stiffness_nm_per_rad',
             'joint_damping_nms_per_rad', 'motor_inertia_kgm2', 'joint_stiffness_factor')
ZERO_OK = ('joint_damping_nms_per_rad',)    # per-joint values that may be 0; the rest > 0


@dataclass(frozen=True)
class ArmParams:
    """The arm's physical parameters, one value per joint (link i hangs on joint i).

    Parameters
    ----------
    link_lengths_m : tuple of float
        Link lengths l_i (m).
    link_masses_kg : tuple of float
        Link masses m_i (kg), uniform rods.
    joint_stiffness_nm_per_rad : tuple of float
        Healthy joint stiffness K_i (N·m/rad).
    joint_damping_nms_per_rad : tuple of float
        Joint damping D_i (N·m·s/rad).
    motor_inertia_kgm2 : tuple of float
        Motor inertia B_i reflected to the joint side (kg·m²).
    joint_stiffness_factor : tuple of float
        Factor f_i on each K_i (1 = healthy, 0.8 = a 20 % stiffness loss).
    servo_bandwidth_hz : float
        ω_s/2π of each motor's PD servo on its own inertia (Hz).
    servo_damping_ratio : float
        ζ_s of that servo.
    """

    link_lengths_m: tuple[float, ...] = DEFAULT_LINK_LENGTHS_M[:2]
    link_masses_kg: tuple[float, ...] = DEFAULT_LINK_MASSES_KG[:2]
    joint_stiffness_nm_per_rad: tuple[float, ...] = DEFAULT_JOINT_STIFFNESS_NM_PER_RAD[:2]
    joint_damping_nms_per_rad: tuple[float, ...] = DEFAULT_JOINT_DAMPING_NMS_PER_RAD[:2]
    motor_inertia_kgm2: tuple[float, ...] = DEFAULT_MOTOR_INERTIA_KGM2[:2]
    joint_stiffness_factor: tuple[float, ...] = (1.0, 1.0)
    servo_bandwidth_hz: float = 2.0
    servo_damping_ratio: float = 0.5

    def __post_init__(self) -> None:
        n = len(self.link_lengths_m)
        if n not in N_LINKS:
            raise ValueError(f'link_lengths_m: the arm has 2 or 3 links, got {n} lengths')
        for name in PER_JOINT:
            value = per_joint(name, getattr(self, name), n, name in ZERO_OK)
            object.__setattr__(self, name, value)
        for name in ('servo_bandwidth_hz', 'servo_damping_ratio'):
            object.__setattr__(self, name, checked_float(name, getattr(self, name)))

    @property
    def n_links(self) -> int:
        """Number of links (= joints = motors)."""
        return len(self.link_lengths_m)

    def servo_gains(self) -> tuple[FloatArray, FloatArray]:
        """(K_p in N·m/rad, K_d in N·m·s/rad) of each motor's servo (eq 6)."""
        b = np.asarray(self.motor_inertia_kgm2)
        w = 2 * math.pi * self.servo_bandwidth_hz
        return b * w * w, 2 * self.servo_damping_ratio * b * w

    def effective_stiffness(self) -> FloatArray:
        """f_i K_i of each joint (N·m/rad), eq 4."""
        return np.multiply(self.joint_stiffness_nm_per_rad, self.joint_stiffness_factor,
                           dtype=float)


def checked_float(name: str, value: object, zero_ok: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``zero_ok``); ValueError naming it."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not zero_ok):
        raise ValueError(f'{name} must be {">=" if zero_ok else ">"} 0, got {value!r}')
    return v


def per_joint(name: str, values: object, n: int, zero_ok: bool = False) -> tuple[float, ...]:
    """``values`` as n finite floats, each > 0 (>= 0 with ``zero_ok``); ValueError naming it."""
    try:
        v = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be numbers, got {values!r}') from None
    if v.size != n:
        raise ValueError(f'{name} needs {n} values (one per joint), got {v.size}')
    if not np.all(np.isfinite(v)) or np.any(v < 0) or (not zero_ok and np.any(v == 0)):
        raise ValueError(f'{name} must be {">= 0" if zero_ok else "> 0"}, got {v.tolist()}')
    return tuple(v.tolist())


def chain_coefficients(params: ArmParams) -> FloatArray:
    """The constant a_jk of eq 2 (kg·m²), shape (n, n), symmetric."""
    length = np.asarray(params.link_lengths_m)
    mass = np.asarray(params.link_masses_kg)
    beyond = np.concatenate([np.cumsum(mass[::-1])[::-1][1:], [0.0]])   # Σ_{i>j} m_i
    n = params.n_links
    a = np.empty((n, n))
    for j in range(n):
        a[j, j] = mass[j] * length[j] ** 2 / 3 + beyond[j] * length[j] ** 2
        for k in range(j + 1, n):
            a[j, k] = a[k, j] = length[j] * (mass[k] * length[k] / 2 + beyond[k] * length[k])
    return a


def mass_matrix(params: ArmParams, q_rad: FloatArray) -> FloatArray:
    """M(q) of eq 3 in joint coordinates (kg·m²), shape (n, n), at joint angles q (rad)."""
    phi = np.cumsum(q_rad)
    m_abs = chain_coefficients(params) * np.cos(phi[:, None] - phi[None, :])
    s = np.tril(np.ones((params.n_links, params.n_links)))
    return s.T @ m_abs @ s


@dataclass(frozen=True)
class Modes:
    """The undamped modes of eq 7, ascending.

    Parameters
    ----------
    freq_hz : ndarray, shape (2n,)
        Natural frequencies (Hz).
    damping_ratio : ndarray, shape (2n,)
        Modal damping ratios φᵀCφ/(2ω) of the mass-normalised shapes.
    shapes : ndarray, shape (2n, 2n)
        Mass-normalised shapes as columns, rows (q_1..q_n, θ_1..θ_n) (rad).
    joint_energy : ndarray, shape (n, 2n)
        Share of each mode's strain energy in each joint spring (columns sum to <= 1;
        the rest is in the servos).
    """

    freq_hz: FloatArray
    damping_ratio: FloatArray
    shapes: FloatArray
    joint_energy: FloatArray


def linear_matrices(params: ArmParams,
                    q_rad: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(M_x, C_x, K_x) of eq 7 at pose q (rad), each (2n, 2n), in SI units."""
    n = params.n_links
    kp, kd = params.servo_gains()
    k = np.diag(params.effective_stiffness())
    d = np.diag(params.joint_damping_nms_per_rad)
    mass = np.zeros((2 * n, 2 * n))
    mass[:n, :n] = mass_matrix(params, np.asarray(q_rad, float))
    mass[n:, n:] = np.diag(params.motor_inertia_kgm2)
    return (mass, np.block([[d, -d], [-d, d + np.diag(kd)]]),
            np.block([[k, -k], [-k, k + np.diag(kp)]]))


def modal_analysis(params: ArmParams, q_rad: FloatArray) -> Modes:
    """The modes of eq 7 at pose ``q_rad`` (n joint angles, rad)."""
    q = np.asarray(q_rad, dtype=float).ravel()
    if q.size != params.n_links or not np.all(np.isfinite(q)):
        raise ValueError(f'a pose is {params.n_links} finite joint angles, got {q.tolist()}')
    mass, damping, stiffness = linear_matrices(params, q)
    omega2, shapes = scipy.linalg.eigh(stiffness, mass)    # mass-normalised: φᵀ M φ = 1
    omega = np.sqrt(np.maximum(omega2, 0.0))
    zeta = np.einsum('im,ij,jm->m', shapes, damping, shapes) / (2 * omega)
    n = params.n_links
    stretch = shapes[n:] - shapes[:n]                        # θ - q of each joint
    energy = params.effective_stiffness()[:, None] * stretch ** 2 / omega2[None, :]
    return Modes(omega / (2 * math.pi), zeta, shapes, energy)


def joint_modes(modes: Modes) -> list[int]:
    """Index of the mode each joint's spring dominates (most of its strain energy), per joint."""
    return [int(np.argmax(row)) for row in modes.joint_energy]
