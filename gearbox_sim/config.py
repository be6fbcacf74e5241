"""The gearbox simulator's configuration: one frozen dataclass, checked in one place (no ROS).

``SimulatorConfig`` holds every setting of :class:`gearbox_sim.simulator.GearboxSimulator`;
its ``__post_init__`` checks each field and names it in the error. The one check it
leaves out needs a modal analysis (the sample rate against the highest natural
frequency): the simulator makes it, once per configuration (``GearboxSimulator.check``).
A change is ``dataclasses.replace(config, ...)`` (validated again) and one
``GearboxSimulator.reconfigure``.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from gearbox_sim import excitation, faults
from gearbox_sim.model import GearboxParams


@dataclass(frozen=True)
class SimulatorConfig:
    """Settings of the gearbox simulator (units in the names).

    Parameters
    ----------
    params : the gearbox model (paper Table 1 by default).
    sample_rate_hz : output sample rate (Hz).
    seed : seed of the torque-fluctuation and sensor-noise generators; fixed once built.
    mean_torque_nm : mean drive torque on the sun (N·m).
    torque_psd_nm2_per_hz : one-sided PSD of the sun-torque fluctuation (N²·m²/Hz).
    torque_band_hz : (low, high) band of that fluctuation (Hz); high 0 = Nyquist.
    noise_rel : sensor noise SD relative to each channel's SD over a block.
    input_speed_rpm : sun speed (rpm).
    stiffness_factor : uniform mesh-stiffness factor.
    mesh_factors : per-mesh factors, 2N values in ``mesh_names`` order (None or one value:
        every mesh alike); stored as 2N floats.
    backlash_enabled, backlash_mm : backlash (eq 24) on every mesh, b in mm.
    backlash_sigma_rel : sigma·b of eq 24 (tanh sharpness).
    max_omega_h : accuracy of the nonlinear integrator (omega_max·h_sub at most this).
    mesh_stiffness_variation : healthy mesh-wave amplitude a, 0 <= a < 1.
    mesh_wave : shape of that wave ('rectangular' or 'cosine').
    contact_ratio : epsilon of the wave.
    crack : the tooth crack simulated, or None.
    """

    params: GearboxParams = field(default_factory=GearboxParams)
    sample_rate_hz: float = 5000.0
    seed: int = 0
    mean_torque_nm: float = 100.0
    torque_psd_nm2_per_hz: float = excitation.DEFAULT_TORQUE_PSD
    torque_band_hz: tuple[float, float] = (0.0, 0.0)
    noise_rel: float = 0.0
    input_speed_rpm: float = 1500.0
    stiffness_factor: float = 1.0
    mesh_factors: Optional[tuple[float, ...]] = None
    backlash_enabled: bool = False
    backlash_mm: float = 0.1
    backlash_sigma_rel: float = faults.DEFAULT_SIGMA_REL
    max_omega_h: float = 0.1
    mesh_stiffness_variation: float = 0.0
    mesh_wave: str = 'rectangular'
    contact_ratio: float = 1.6
    crack: Optional[faults.Crack] = None

    def __post_init__(self) -> None:
        """Check every field (ValueError naming the bad one) and store it normalised."""
        if not isinstance(self.params, GearboxParams):
            raise ValueError('params must be a GearboxParams')
        self.params.validate()
        fs = _positive('sample_rate_hz', self.sample_rate_hz)
        wave, eps = faults.check_wave(self.mesh_wave, self.contact_ratio)
        checked = {
            'sample_rate_hz': fs,
            'seed': int(self.seed),
            'mean_torque_nm': _finite('mean_torque_nm', self.mean_torque_nm),
            'torque_psd_nm2_per_hz': excitation.check_psd(self.torque_psd_nm2_per_hz),
            'torque_band_hz': excitation.check_band(self.torque_band_hz, fs),
            'noise_rel': _nonneg('noise_rel', self.noise_rel),
            'input_speed_rpm': _nonneg('input_speed_rpm', self.input_speed_rpm),
            'stiffness_factor': _positive('stiffness_factor', self.stiffness_factor),
            'mesh_factors': _mesh_factors(self.mesh_factors, self.params.n_meshes),
            'backlash_enabled': bool(self.backlash_enabled),
            'backlash_mm': _nonneg('backlash_mm', self.backlash_mm),
            'backlash_sigma_rel': _positive('backlash_sigma_rel', self.backlash_sigma_rel),
            'max_omega_h': _positive('max_omega_h', self.max_omega_h),
            'mesh_stiffness_variation': _fraction('mesh_stiffness_variation',
                                                  self.mesh_stiffness_variation),
            'mesh_wave': wave,
            'contact_ratio': eps,
        }
        for name, value in checked.items():   # frozen: the normalised values go in once
            object.__setattr__(self, name, value)
        if self.crack is not None:
            if not isinstance(self.crack, faults.Crack):
                raise ValueError('crack must be a gearbox_sim.faults.Crack or None')
            self.crack.validate(self.params.n_planets)

    def static_mesh_factors(self) -> np.ndarray:
        """(2N,) stiffness factors of the meshes: uniform × per-mesh (crack excluded)."""
        return self.stiffness_factor * np.asarray(self.mesh_factors)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> SimulatorConfig:
        """Return the configuration gearbox_sim's node parameters give.

        Names are as in ``gearbox_sim --help``; a name missing from ``values`` keeps the
        default. The node's own settings (pacing, clock, block size, joint-state output)
        are not used. ``crack_mesh`` '' or missing = no crack; a crack's window takes the
        mesh wave's shape and contact ratio.
        """
        model = {f.name: values[f.name] for f in dataclasses.fields(GearboxParams)
                 if f.name in values}
        kw = {name: values[name] for name in _SAME_NAME if name in values}
        if 'mesh_stiffness_factor' in values:
            kw['stiffness_factor'] = values['mesh_stiffness_factor']
        if 'torque_band_low_hz' in values or 'torque_band_high_hz' in values:
            kw['torque_band_hz'] = (values.get('torque_band_low_hz', 0.0),
                                    values.get('torque_band_high_hz', 0.0))
        if kw.get('mesh_factors') is not None:
            kw['mesh_factors'] = tuple(kw['mesh_factors'])
        if values.get('crack_mesh'):
            kw['crack'] = _crack(values)
        return cls(GearboxParams(**model), **kw)


# Node parameters that are SimulatorConfig fields of the same name.
_SAME_NAME = ('sample_rate_hz', 'seed', 'mean_torque_nm', 'torque_psd_nm2_per_hz', 'noise_rel',
              'input_speed_rpm', 'mesh_factors', 'backlash_enabled', 'backlash_mm',
              'mesh_stiffness_variation', 'mesh_wave', 'contact_ratio')
_CRACK_DEFAULTS = faults.Crack()


def _crack(values: Mapping[str, Any]) -> faults.Crack:
    """Return the crack the ``crack_*`` parameters describe (ValueError naming the bad value)."""
    def get(name: str, default: Any) -> Any:
        return values.get('crack_' + name, default)
    d = _CRACK_DEFAULTS
    try:
        return faults.Crack(
            mesh=values['crack_mesh'], depth=float(get('depth', d.depth)),
            onset_s=float(get('onset_s', d.onset_s)),
            growth_per_s=float(get('growth_per_s', d.growth_per_s)),
            localized=bool(get('localized', d.localized)), gear=get('gear', d.gear),
            shape=values.get('mesh_wave', d.shape),
            contact_ratio=float(values.get('contact_ratio', d.contact_ratio)))
    except (TypeError, ValueError) as exc:
        raise ValueError(f'bad crack value: {exc}') from None


def _mesh_factors(factors: Any, n_meshes: int) -> tuple[float, ...]:
    if factors is None:
        return (1.0,) * n_meshes
    f = np.asarray(factors, dtype=float).ravel()
    if f.size == 1:
        f = np.full(n_meshes, f[0])
    if f.size != n_meshes:
        raise ValueError(f'mesh_factors needs {n_meshes} values (one per mesh), got {f.size}')
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f'mesh stiffness factors must be positive, got {f.tolist()}')
    return tuple(f.tolist())


def _finite(name: str, v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, got {v!r}') from None
    if not math.isfinite(x):
        raise ValueError(f'{name} must be finite, got {x!r}')
    return x


def _nonneg(name: str, v: Any) -> float:
    x = _finite(name, v)
    if x < 0:
        raise ValueError(f'{name} must be >= 0, got {x!r}')
    return x


def _fraction(name: str, v: Any) -> float:
    x = _nonneg(name, v)
    if x >= 1:
        raise ValueError(f'{name} must be < 1, got {x!r}')
    return x


def _positive(name: str, v: Any) -> float:
    x = _finite(name, v)
    if x <= 0:
        raise ValueError(f'{name} must be > 0, got {x!r}')
    return x
