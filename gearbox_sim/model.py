"""Torsional lumped-parameter model of a planetary gearbox (seed paper 1, eqs 7-20).

Degrees of freedom Θ = (θ_s, θ_p1 .. θ_pN, θ_c) in rad, ring fixed; the
equations of motion are eq 10, M Θ̈ + C Θ̇ + K Θ = F.

Units (ARCHITECTURE §5; they reproduce the paper's eqs 22-23 and Table 2 exactly):
radii in mm, so a mesh deflection gᵀΘ is in mm; mesh stiffness k in the
paper's scaled unit (its "10^8" is k = 100); inertias in kg·m²; the carrier
term of M is J_c + N·m_p·r_c² with r_c in metres. Then K/M has units 1/s²,
torques are in N·m and eigenvalues in rad²/s².

No ROS import: this module is usable on its own (notebooks, CLI, tests).
"""
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from cm_base.arrays import BoolArray, ComplexArray, FloatArray

DAMPING_MODELS = ('modal', 'mesh')
RADII = ('paper', 'base')
# Relative disagreement between the model's sun/carrier ratio and 1 + Z_r/Z_s
# beyond which fault_frequencies_hz warns.
KINEMATICS_RTOL = 1e-3


class KinematicsWarning(UserWarning):
    """The model's rigid-body sun/carrier ratio is not the one the tooth counts give."""


@dataclass(frozen=True)
class GearboxParams:
    """Gearbox parameters; defaults are the paper's Table 1 and case study.

    Attributes
    ----------
    n_planets : number of planets N (≥ 2), equally spaced.
    sun_radius_mm, planet_radius_mm : pitch radii r_s, r_p (mm).
    carrier_radius_mm : r_k = r_c, planet-centre radius of the carrier (mm).
    pressure_angle_deg : α (degrees).
    mesh_stiffness : k of every sun–planet and ring–planet mesh (paper unit, 100 ≙ "10^8").
    sun_inertia, planet_inertia, carrier_inertia : J_s, J_p, J_c (kg·m²). Table 1's
        values cannot be right for its masses and radii: J/(m R²) = 594 for the
        sun (0.39 against 0.40 kg × (40.5 mm)²), where a solid disc gives 0.5 and
        no body exceeds 1; they are probably in 10⁻³ kg·m². They are kept, since
        eqs 22-23 and Table 2 follow from them.
    planet_mass : m_p (kg), adds N·m_p·r_c² to the carrier (eq 12).
    damping_model : 'modal' (default: C = M Φ diag(2γ) Φᵀ M, every mode decays
        at γ = modal_damping_per_s) or 'mesh' (the literal eq 13, C = Σ c_d g gᵀ
        with c_d = mesh_damping; overdamped with the paper's c = 10).
    modal_damping_per_s : γ (1/s), the paper's "c = 10 for all vibrations" read as modal decay rate.
    mesh_damping : c_d of eq 13, in the same scaled unit as k (radii in mm): 1 ≙ 10⁶ N·s/m,
        so the paper's c = 10 read as c_d would be 10⁷ N·s/m (heavily overdamped;
        measured gear-mesh damping is of order 10³ N·s/m, c_d ≈ 0.001).
    radii : 'paper' (default): eq 14 as printed, pitch radii r_s, r_p on the gears and
        r_c·cos α on the carrier; its rigid-body sun/carrier ratio is
        2 r_c cos α / r_s = 4.153. 'base': base radii r·cos α on every body (Lin &
        Parker), ratio 2 r_c / r_s = 4.568. Table 1's tooth counts give
        1 + Z_r/Z_s = 4.667 (with Z_r ≠ Z_s + 2 Z_p and r_c ≠ r_s + r_p, Table 1 is not
        exactly consistent with itself either).
    sun_teeth, planet_teeth, ring_teeth : Z_s, Z_p, Z_r (Table 1), for mesh and fault frequencies.
    """

    n_planets: int = 3
    sun_radius_mm: float = 40.5
    planet_radius_mm: float = 52.5
    carrier_radius_mm: float = 92.5
    pressure_angle_deg: float = 24.6
    mesh_stiffness: float = 100.0
    sun_inertia: float = 0.39
    planet_inertia: float = 0.61
    carrier_inertia: float = 3.00
    planet_mass: float = 0.66
    damping_model: str = 'modal'
    modal_damping_per_s: float = 10.0
    mesh_damping: float = 10.0
    sun_teeth: int = 27
    planet_teeth: int = 35
    ring_teeth: int = 99
    radii: str = 'paper'

    @property
    def n_dof(self) -> int:
        """Number of degrees of freedom, N + 2."""
        return self.n_planets + 2

    @property
    def n_meshes(self) -> int:
        """Number of meshes, 2N (N sun–planet, N ring–planet)."""
        return 2 * self.n_planets

    def replace(self, **changes: Any) -> 'GearboxParams':
        """Return a copy with some fields changed (validated)."""
        p = replace(self, **changes)
        p.validate()
        return p

    def validate(self) -> 'GearboxParams':
        """Raise ValueError('one-line reason') if the parameters are physically impossible."""
        if isinstance(self.n_planets, bool) or int(self.n_planets) != self.n_planets:
            raise ValueError(f'n_planets must be an integer, got {self.n_planets!r}')
        if self.n_planets < 2:
            raise ValueError(f'n_planets must be at least 2, got {self.n_planets}')
        positive = ('sun_radius_mm', 'planet_radius_mm', 'carrier_radius_mm', 'mesh_stiffness',
                    'sun_inertia', 'planet_inertia', 'carrier_inertia')
        for name in positive:
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f'{name} must be a positive finite number, got {v!r}')
        for name in ('planet_mass', 'modal_damping_per_s', 'mesh_damping'):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f'{name} must be a non-negative finite number, got {v!r}')
        if not 0 <= self.pressure_angle_deg < 90:
            raise ValueError(f'pressure_angle_deg must be in [0, 90), got {self.pressure_angle_deg!r}')
        if self.radii not in RADII:
            raise ValueError(f"radii must be one of {RADII}, got {self.radii!r}")
        if self.damping_model not in DAMPING_MODELS:
            raise ValueError(f"damping_model must be one of {DAMPING_MODELS}, got {self.damping_model!r}")
        for name in ('sun_teeth', 'planet_teeth', 'ring_teeth'):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f'{name} must be a positive integer, got {v!r}')
        return self


def mesh_names(n_planets: int) -> list[str]:
    """Return the mesh labels in the row order of :func:`mesh_vectors`."""
    return ([f'sun_planet_{j}' for j in range(1, n_planets + 1)]
            + [f'ring_planet_{j}' for j in range(1, n_planets + 1)])


def dof_names(n_planets: int) -> list[str]:
    """Return the body labels in the order of Θ: sun, planet_1..planet_N, carrier."""
    return ['sun'] + [f'planet_{j}' for j in range(1, n_planets + 1)] + ['carrier']


def mesh_vectors(params: GearboxParams) -> tuple[FloatArray, list[str]]:
    """Build the mesh-deflection vectors g (ARCHITECTURE §5), one row per mesh.

    sun–planet j: g = (r_s at sun, −r_p at planet j, −r_k·cos α at carrier);
    ring–planet j: g = (r_p at planet j, −r_k·cos α at carrier); with
    ``radii='base'`` r_s and r_p are multiplied by cos α too. The deflection
    of mesh m is (G Θ)_m in mm, K = Gᵀ diag(k) G reproduces eq 14 and Ψ of
    eq 21 is Gᵀ [k f(G Θ, b)].

    Parameters
    ----------
    params : GearboxParams

    Returns
    -------
    G : ndarray, shape (2N, N+2)
        The vectors (mm per rad).
    names : list of str
        The 2N mesh labels ('sun_planet_1'.., 'ring_planet_1'..).
    """
    n = params.n_planets
    rs, rp, rk = _mesh_radii(params)
    G = np.zeros((2 * n, n + 2))
    for j in range(n):
        G[j, 0] = rs
        G[j, 1 + j] = -rp
        G[j, n + 1] = -rk
        G[n + j, 1 + j] = rp
        G[n + j, n + 1] = -rk
    return G, mesh_names(n)


def _mesh_radii(params: GearboxParams) -> tuple[float, float, float]:
    """Lever arms (mm) of sun, planet and carrier in the mesh vectors."""
    cos_a = np.cos(np.radians(params.pressure_angle_deg))
    gear = cos_a if params.radii == 'base' else 1.0
    return (params.sun_radius_mm * gear, params.planet_radius_mm * gear,
            params.carrier_radius_mm * cos_a)


def kinematic_ratios(params: GearboxParams) -> tuple[float, float]:
    """Return the sun/carrier speed ratios (model, teeth).

    The model's, of its rigid-body mode, is 2 r_c'/r_s' with the lever arms of the mesh
    vectors; the tooth counts' is 1 + Z_r/Z_s (ring fixed).
    """
    rs, _, rk = _mesh_radii(params)
    return 2 * rk / rs, 1 + params.ring_teeth / params.sun_teeth


def _factors(params: GearboxParams, mesh_factors: ArrayLike | None) -> FloatArray:
    """Per-mesh stiffness factors as an array of 2N positive numbers (None → ones)."""
    if mesh_factors is None:
        return np.ones(params.n_meshes)
    f = np.broadcast_to(np.asarray(mesh_factors, dtype=float), (params.n_meshes,)).copy()
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f'mesh stiffness factors must be positive finite numbers, got {f.tolist()}')
    return f


def mass_matrix(params: GearboxParams) -> FloatArray:
    """Build M of eq 12 (kg·m²): diag(J_s, J_p.., J_c + N·m_p·r_c²) with r_c in metres."""
    rc_m = params.carrier_radius_mm * 1e-3
    carrier = params.carrier_inertia + params.n_planets * params.planet_mass * rc_m ** 2
    return np.diag([params.sun_inertia] + [params.planet_inertia] * params.n_planets + [carrier])


def stiffness_matrix(params: GearboxParams, mesh_factors: ArrayLike | None = None) -> FloatArray:
    """Build K of eq 14 (N·m/rad), K = Σ_m k·f_m g_m g_mᵀ, shape (N+2, N+2).

    ``mesh_factors`` (scalar or 2N values) scale each mesh.
    """
    G, _ = mesh_vectors(params)
    k = params.mesh_stiffness * _factors(params, mesh_factors)
    return G.T @ (k[:, None] * G)


def damping_matrix(params: GearboxParams, mesh_factors: ArrayLike | None = None) -> FloatArray:
    """Build C of the equations of motion (N·m·s/rad), shape (N+2, N+2).

    'modal': C = M Φ diag(2γ) Φᵀ M with Φ the mass-normalised modes of the model
    with these mesh factors and γ = modal_damping_per_s for every flexible mode
    (0 for the rigid-body mode, so the shaft rotation is undamped).
    'mesh': the literal eq 13, C = Σ c_d g gᵀ (damping does not crack, so
    mesh_factors do not scale it).
    """
    if params.damping_model == 'mesh':
        G, _ = mesh_vectors(params)
        return params.mesh_damping * (G.T @ G)
    modes = modal_analysis(params, mesh_factors, _with_damping=False)
    M = mass_matrix(params)
    gamma = np.where(modes.rigid, 0.0, params.modal_damping_per_s)
    MPhi = M @ modes.shapes
    C: FloatArray = (MPhi * (2 * gamma)) @ MPhi.T
    return C


@dataclass
class Modes:
    """Result of :func:`modal_analysis` (eqs 15-18), all modes including the rigid one.

    eigenvalues : λ_i of K V = λ M V (rad²/s²), ascending.
    omega0_rad_s : undamped natural frequencies ω0_i = √λ_i (rad/s).
    freq_hz : ω0_i / 2π (Hz).
    shapes : Φ, mass-normalised columns (Φᵀ M Φ = I).
    damping_per_s : γ_i, diagonal of Φᵀ C Φ (1/s). For 'modal' damping this is
        exactly diagonal; for 'mesh' it is the diagonal of a possibly full matrix.
    rigid : bool mask of the rigid-body mode(s) (λ ≈ 0).
    """

    eigenvalues: FloatArray
    omega0_rad_s: FloatArray
    freq_hz: FloatArray
    shapes: FloatArray
    damping_per_s: FloatArray
    rigid: BoolArray

    @property
    def flexible(self) -> BoolArray:
        """Mask of the flexible modes."""
        return ~self.rigid


def modal_analysis(params: GearboxParams, mesh_factors: ArrayLike | None = None,
                   _with_damping: bool = True) -> Modes:
    """Solve eq 15, K V = λ M V: eigenvalues, natural frequencies, mass-normalised shapes.

    Returns a :class:`Modes`. The rigid-body mode (λ = 0, shaft rotation) is
    set to exactly 0 and flagged in ``rigid``. Shapes are mass-normalised and
    sign-fixed (largest component positive) so they are reproducible.
    """
    params.validate()
    M = mass_matrix(params)
    K = stiffness_matrix(params, mesh_factors)
    lam, phi = scipy.linalg.eigh(K, M)
    scale = np.max(np.abs(lam))
    rigid = np.abs(lam) < 1e-9 * scale
    lam = np.where(rigid, 0.0, lam)
    # Deterministic signs: the entry of largest magnitude is positive.
    idx = np.argmax(np.abs(phi), axis=0)
    phi = phi * np.sign(phi[idx, np.arange(phi.shape[1])])
    phi = phi / np.sqrt(np.einsum('ij,ik,kj->j', phi, M, phi))
    omega0 = np.sqrt(lam)
    if _with_damping:
        C = damping_matrix(params, mesh_factors)
        gamma = 0.5 * np.einsum('ij,ik,kj->j', phi, C, phi)
    else:
        gamma = np.where(rigid, 0.0, params.modal_damping_per_s)
    return Modes(eigenvalues=lam, omega0_rad_s=omega0, freq_hz=omega0 / (2 * np.pi),
                 shapes=phi, damping_per_s=gamma, rigid=rigid)


def frf(params: GearboxParams, omega_rad_s: ArrayLike,
        mesh_factors: ArrayLike | None = None) -> ComplexArray:
    """Compute the receptance matrix H(ω) of eqs 19-20 (rad per N·m).

    H(ω) = Σ_i φ_i φ_iᵀ / (ω0_i² − ω² + 2iωγ_i) over the flexible modes; the
    rigid-body mode (shaft rotation) is left out, as the simulator removes it
    from its outputs. For 'mesh' damping, which is not diagonal in modal
    space, H is the exact (K − ω²M + iωC)⁻¹ restricted to the flexible modes.
    H[:, i, j] is the response of body i to a unit torque on body j; any force
    vector with zero rigid-mode component (e.g. a drive torque balanced by the
    load) gets its exact response from it.

    Parameters
    ----------
    params : GearboxParams
    omega_rad_s : array_like, shape (W,)
        Angular frequencies (rad/s).
    mesh_factors : array_like or None
        Per-mesh stiffness factors (None: healthy).

    Returns
    -------
    ndarray, shape (W, N+2, N+2)
    """
    omega = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
    modes = modal_analysis(params, mesh_factors)
    phi = modes.shapes[:, modes.flexible]
    w2 = modes.eigenvalues[modes.flexible]
    if params.damping_model == 'modal':
        g = modes.damping_per_s[modes.flexible]
        den = w2[None, :] - omega[:, None] ** 2 + 2j * omega[:, None] * g[None, :]
        H: ComplexArray = np.einsum('im,wm,jm->wij', phi, 1.0 / den, phi)
        return H
    Cm = phi.T @ damping_matrix(params, mesh_factors) @ phi
    out = np.empty((omega.size, params.n_dof, params.n_dof), dtype=complex)
    for i, w in enumerate(omega):
        Z = np.diag(w2 - w ** 2) + 1j * w * Cm
        out[i] = phi @ np.linalg.solve(Z, phi.T)
    return out


def mesh_frequency_hz(params: GearboxParams, input_speed_rpm: float) -> float:
    """Return the gear-mesh frequency f_m = Z_r·f_c (Hz) for a sun (input) speed in rpm, ring fixed.

    Carrier speed f_c = f_s·Z_s / (Z_s + Z_r) (planetary reduction, ring fixed).
    """
    f_sun = input_speed_rpm / 60.0
    f_carrier = f_sun * params.sun_teeth / (params.sun_teeth + params.ring_teeth)
    return params.ring_teeth * f_carrier


def fault_frequencies_hz(params: GearboxParams, input_speed_rpm: float) -> dict[str, float]:
    """Return the characteristic frequencies (Hz) at a sun speed in rpm (ARCHITECTURE §5).

    Returns dict: sun_hz, carrier_hz, mesh_hz (f_m = Z_r f_c), sun_fault_hz
    (N·f_m/Z_s: a cracked sun tooth meets a planet), planet_fault_hz (f_m/Z_p:
    a cracked planet tooth meets the sun, or the ring).

    Warns (:class:`KinematicsWarning`) when the model's rigid-body ratio
    (:func:`kinematic_ratios`) differs from the tooth counts' by more than
    KINEMATICS_RTOL, as it does for Table 1 with either ``radii``.
    """
    model, teeth = kinematic_ratios(params)
    if abs(model / teeth - 1) > KINEMATICS_RTOL:
        warnings.warn(f'the model turns the carrier {model:.4g} times slower than the sun '
                      f'(radii {params.radii!r}), the tooth counts {teeth:.4g} times: these '
                      'frequencies follow the tooth counts', KinematicsWarning, stacklevel=2)
    f_m = mesh_frequency_hz(params, input_speed_rpm)
    f_s = input_speed_rpm / 60.0
    return {
        'sun_hz': f_s,
        'carrier_hz': f_m / params.ring_teeth,
        'mesh_hz': f_m,
        'sun_fault_hz': params.n_planets * f_m / params.sun_teeth,
        'planet_fault_hz': f_m / params.planet_teeth,
    }
