"""Streaming simulator of the planetary gearbox: blocks of samples at a fixed rate (no ROS import).

Input: a mean drive torque T_D on the sun with a balancing load torque T_L on
the carrier (T_L = T_D·φ0_s/φ0_c, so the rigid-body mode φ0 gets no net
torque), plus a broadband fluctuation of the sun torque with a one-sided PSD
``torque_psd_nm2_per_hz`` (N²·m²/Hz) over a band
(:mod:`gearbox_sim.excitation`), joined linearly between samples
(first-order hold). The level does not depend on the sample rate. The
FRF from the ``input_torque`` channel to the body channels is then H(ω)[:, sun]
of eq 19-20 (:func:`gearbox_sim.model.frf`).

Output channels: ``time`` (s, simulated time since start), ``input_torque``
(N·m, sun torque), ``sun``, ``planet_1``.. ``planet_N``, ``carrier``: angular
vibration (rad) of each body with the rigid-body rotation removed (the
flexible-mode part Φ_e y of Θ, eq 18), plus relative sensor noise.

Integrators (see :mod:`gearbox_sim.integrators`): the linear model is
discretised exactly (first-order hold of the input); backlash (eq 21, 24)
and a localised tooth crack (time-varying mesh stiffness) go through an
exponential predictor-corrector integrator with substeps, which reduces to
the exact linear step when neither is present.
"""
import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, Optional

import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike

from cm_base.arrays import FloatArray
from gearbox_sim import excitation, faults, integrators
from gearbox_sim.config import SimulatorConfig
from gearbox_sim.model import (GearboxParams, Modes, damping_matrix, dof_names, fault_frequencies_hz,
                               mass_matrix, mesh_frequency_hz, mesh_names, mesh_vectors,
                               modal_analysis, stiffness_matrix)

# The sample rate must give at least this many samples per period of the
# highest natural frequency (keeps that mode well inside the Nyquist band).
MIN_SAMPLES_PER_PERIOD = 4.0
# Substeps of the nonlinear integrator across one smoothed edge of the rectangular
# mesh wave: the rms error against solve_ivp is 0.3 % at 3, 0.1 % at 6 (3000 rpm).
EDGE_SUBSTEPS = 5


class GearboxSimulator:
    """Planetary gearbox torsional vibration, produced block by block.

    Parameters
    ----------
    params : GearboxParams (paper's Table 1 by default).
    sample_rate_hz : output sample rate (Hz), default 5 kHz; must exceed
        MIN_SAMPLES_PER_PERIOD × the highest natural frequency.
    seed : seed of the torque-fluctuation and sensor-noise generators (deterministic output).
    mean_torque_nm : mean drive torque on the sun T_D (N·m); the carrier carries the balancing load.
    torque_psd_nm2_per_hz : one-sided PSD S0 (N²·m²/Hz) of the broadband sun-torque
        fluctuation in its band (default 0.16: 20 N·m rms per sample at 5 kHz).
    torque_band_hz : (f_lo, f_hi) of that band (Hz); f_hi = 0 (default) = up to fs/2.
    noise_rel : sensor noise on the body channels, standard deviation relative to the
        standard deviation of each channel over the block (0 = none).
    input_speed_rpm : sun (input) speed (rpm), ring fixed; sets the carrier speed
        f_c = f_s·Z_s/(Z_s+Z_r) and the mesh frequency f_m = Z_r·f_c that time a
        localised crack and the mesh wave. The vibration is that about this steady
        rotation, which is not in the outputs of :meth:`step`;
        :meth:`rotation_at` gives it (along the rigid-body mode) for joint angles.
    stiffness_factor : uniform mesh stiffness factor (paper Table 2: 0.8 = cracked).
    mesh_factors : per-mesh stiffness factors (2N, order of :func:`mesh_names`), multiply the uniform one.
    backlash_enabled, backlash_mm : backlash b (mm) on every mesh, eq 24 (paper: 0.1 mm).
    backlash_sigma_rel : σ·b of eq 24 (tanh sharpness; transition width b/σ_rel).
    max_omega_h : accuracy knob of the nonlinear integrator: substeps are chosen so
        that ω_max·h_sub ≤ max_omega_h.
    mesh_stiffness_variation : relative amplitude a of the healthy mesh-stiffness
        variation at the mesh frequency (:func:`faults.mesh_variation_factors`:
        1 + a·w, w of peak-to-peak 2, mean 0); 0 (default, the paper's constant
        stiffness) keeps the model linear time-invariant (exact integrator).
    mesh_wave : shape w of that variation: 'rectangular' (default; alternating
        single and double tooth contact, smoothed edges) or 'cosine' (its
        fundamental only). A localised crack's loss takes the same shape.
    contact_ratio : ε of the rectangular wave and of a crack's contact window
        (faults.CONTACT_RATIO_RANGE).
    """

    def __init__(self, params: GearboxParams = GearboxParams(), sample_rate_hz: float = 5000.0,
                 seed: int = 0, mean_torque_nm: float = 100.0,
                 torque_psd_nm2_per_hz: float = excitation.DEFAULT_TORQUE_PSD,
                 torque_band_hz: tuple[float, float] = (0.0, 0.0), noise_rel: float = 0.0,
                 input_speed_rpm: float = 1500.0, stiffness_factor: float = 1.0,
                 mesh_factors: Optional[Sequence[float]] = None, backlash_enabled: bool = False,
                 backlash_mm: float = 0.1, backlash_sigma_rel: float = faults.DEFAULT_SIGMA_REL,
                 max_omega_h: float = 0.1, mesh_stiffness_variation: float = 0.0,
                 mesh_wave: str = 'rectangular', contact_ratio: float = 1.6,
                 crack: Optional[faults.Crack] = None) -> None:
        cfg = SimulatorConfig(
            params, sample_rate_hz, seed, mean_torque_nm, torque_psd_nm2_per_hz, torque_band_hz,
            noise_rel, input_speed_rpm, stiffness_factor,
            None if mesh_factors is None else tuple(np.ravel(mesh_factors).tolist()),
            backlash_enabled, backlash_mm, backlash_sigma_rel, max_omega_h,
            mesh_stiffness_variation, mesh_wave, contact_ratio, crack)
        self._modes_cache: dict[tuple[GearboxParams, bytes], Modes] = {}
        self.check(cfg)
        self._take(cfg)
        seeds = np.random.SeedSequence(cfg.seed).spawn(2)
        self._rng_torque = np.random.Generator(np.random.PCG64(seeds[0]))
        self._rng_noise = np.random.Generator(np.random.PCG64(seeds[1]))
        self._torque = excitation.TorqueFluctuation(self._rng_torque, self._fs,
                                                    cfg.torque_psd_nm2_per_hz, cfg.torque_band_hz)
        self._k: float = 0   # samples since sim time 0 (fractional after a rate change)
        self._cycles = 0.0   # mesh periods elapsed at sim_time_s (integrated over speed changes)
        self._turn = np.zeros(cfg.params.n_dof)   # steady-rotation angles (rad) at sim_time_s
        self._cache: dict[Any, Any] = {}   # modal analyses by their inputs
        integrators.warm_up()
        self._set_basis(cfg.params)
        self._z = self._equilibrium()
        self._u_prev = self._mean_torque
        self._last_z = self._z.copy()

    @classmethod
    def from_config(cls, config: SimulatorConfig) -> 'GearboxSimulator':
        """Return a simulator built from a configuration (sim time 0, static equilibrium)."""
        return cls(**{f.name: getattr(config, f.name) for f in dataclasses.fields(config)})

    def _take(self, cfg: SimulatorConfig) -> None:
        """Hold ``cfg`` (checked) and the values the stepping reads from it."""
        self._config = cfg
        self._params = cfg.params
        self._fs = cfg.sample_rate_hz
        self._mean_torque = cfg.mean_torque_nm
        self._noise_rel = cfg.noise_rel
        self._speed_rpm = cfg.input_speed_rpm
        self._uniform = cfg.stiffness_factor
        self._per_mesh = np.asarray(cfg.mesh_factors)
        self._backlash_on = cfg.backlash_enabled
        self._backlash_mm = cfg.backlash_mm
        self._sigma_rel = cfg.backlash_sigma_rel
        self._max_omega_h = cfg.max_omega_h
        self._variation = cfg.mesh_stiffness_variation
        self._wave, self._eps = cfg.mesh_wave, cfg.contact_ratio
        self._crack = cfg.crack

    @property
    def config(self) -> SimulatorConfig:
        """The configuration in effect."""
        return self._config

    def check(self, config: SimulatorConfig) -> None:
        """Raise ValueError if ``config`` cannot be simulated.

        That is a sample rate below MIN_SAMPLES_PER_PERIOD × the highest natural
        frequency, or a seed other than this simulator's (the field checks ran when
        ``config`` was made).
        """
        if getattr(self, '_config', None) is not None and config.seed != self._config.seed:
            raise ValueError('seed is fixed once the simulator is built')
        self._check_rate(config.sample_rate_hz, config.params, config.static_mesh_factors())

    def reconfigure(self, config: SimulatorConfig) -> None:
        """Simulate with ``config`` from the next sample on (ValueError: refused, nothing changed).

        Simulated time and the physical vibration state carry over; with another number
        of planets the state restarts at static equilibrium.
        """
        self.check(config)
        old = self._config
        moved = config.params != old.params
        state = self._physical(self._z) if moved else None
        if (config.sample_rate_hz, config.torque_psd_nm2_per_hz, config.torque_band_hz) != \
                (old.sample_rate_hz, old.torque_psd_nm2_per_hz, old.torque_band_hz):
            self._torque.set(config.torque_psd_nm2_per_hz, config.torque_band_hz,
                             config.sample_rate_hz)
        t = self.sim_time_s
        self._take(config)
        if config.sample_rate_hz != old.sample_rate_hz:
            self._k = t * self._fs   # may be fractional: time stays continuous
        if state is not None:    # the parameters moved
            self._move_state(old.params, *state)

    def _change(self, **changes: Any) -> None:
        """One setter: the configuration with ``changes``, checked, in effect."""
        self.reconfigure(dataclasses.replace(self._config, **changes))

    # ------------------------------------------------------------------ properties
    @property
    def params(self) -> GearboxParams:
        """The model parameters in effect."""
        return self._params

    @property
    def sample_rate_hz(self) -> float:
        """Output sample rate (Hz)."""
        return self._fs

    @property
    def sim_time_s(self) -> float:
        """Simulated time (s) of the next sample step() will return."""
        return self._k / self._fs

    @property
    def channel_names(self) -> list[str]:
        """Column names of :meth:`step`'s output: time, input_torque, then the bodies."""
        return ['time', 'input_torque'] + dof_names(self._params.n_planets)

    @property
    def mesh_names(self) -> list[str]:
        """Labels of the 2N meshes, in the order of the mesh factors."""
        return mesh_names(self._params.n_planets)

    @property
    def mesh_factors(self) -> FloatArray:
        """Static stiffness factors of the 2N meshes (uniform × per-mesh; crack excluded)."""
        return self._uniform * self._per_mesh

    @property
    def crack(self) -> Optional[faults.Crack]:
        """The tooth crack simulated, None for none."""
        return self._crack

    @property
    def backlash_mm(self) -> float:
        """Active backlash (mm); 0 when backlash is disabled."""
        return self._backlash_mm if self._backlash_on else 0.0

    @property
    def backlash_enabled(self) -> bool:
        """Whether backlash (eq 24) is on."""
        return self._backlash_on

    @property
    def backlash_sigma_rel(self) -> float:
        """σ·b of eq 24 (tanh sharpness relative to the backlash)."""
        return self._sigma_rel

    @property
    def next_input_torque_nm(self) -> float:
        """Sun torque (N·m) at sim_time_s, i.e. of the first row the next step() returns."""
        return self._u_prev

    def next_state(self) -> tuple[FloatArray, FloatArray]:
        """Return (angle_rad, velocity_rad_s), shapes (N+2,), of every body at sim_time_s (rigid rotation removed)."""
        return self._physical(self._z)

    @property
    def noise_rel(self) -> float:
        """Sensor noise, standard deviation relative to each channel's over the block."""
        return self._noise_rel

    @property
    def mean_torque_nm(self) -> float:
        """Mean drive torque on the sun T_D (N·m)."""
        return self._mean_torque

    @property
    def load_torque_nm(self) -> float:
        """Balancing load torque on the carrier T_L = T_D·φ0_s/φ0_c (N·m)."""
        return float(self._mean_torque * self._rigid[0] / self._rigid[-1])

    @property
    def input_speed_rpm(self) -> float:
        """Sun (input) speed (rpm)."""
        return self._speed_rpm

    def mesh_cycles_at(self, t_s: ArrayLike) -> FloatArray:
        """Return the mesh periods elapsed at times ``t_s`` (s) ≥ sim_time_s, at the current speed.

        Parameters
        ----------
        t_s : array_like, any shape
            Simulated times (s).

        Returns
        -------
        ndarray, shape of ``t_s``
            Mesh periods since sim time 0 (integrated over earlier speed changes).
        """
        f_m = mesh_frequency_hz(self._params, self._speed_rpm)
        return self._cycles + f_m * (np.asarray(t_s, dtype=float) - self.sim_time_s)

    def frequencies_hz(self) -> dict[str, float]:
        """Return the mesh, carrier, sun and fault frequencies (Hz) at the input speed (ARCHITECTURE §5)."""
        return fault_frequencies_hz(self._params, self._speed_rpm)

    # ------------------------------------------------------------------ checks
    def check_sample_rate(self, sample_rate_hz: Optional[float] = None,
                          params: Optional[GearboxParams] = None,
                          mesh_factors: Optional[np.ndarray] = None) -> None:
        """Raise ValueError if the sample rate (Hz) is too low for the highest natural frequency.

        Arguments None: the current ones.
        """
        self._check_rate(self._fs if sample_rate_hz is None else sample_rate_hz,
                         self._params if params is None else params,
                         self.mesh_factors if mesh_factors is None else mesh_factors)

    def _check_rate(self, fs: float, params: GearboxParams, factors: np.ndarray) -> None:
        f_max = float(np.max(self._modes(params, factors).freq_hz))
        if fs < MIN_SAMPLES_PER_PERIOD * f_max:
            raise ValueError(f'sample_rate_hz {fs:g} too low: the highest mode is {f_max:.1f} Hz, '
                             f'needs at least {MIN_SAMPLES_PER_PERIOD * f_max:.0f} Hz')

    def _modes(self, params: GearboxParams, factors: np.ndarray) -> Modes:
        """Return modal_analysis(params, factors), remembered.

        A change's check, the change and the ground truth published after it share one
        eigen-solve.
        """
        f = np.asarray(factors, dtype=float)
        key = (params, f.tobytes())
        modes = self._modes_cache.get(key)
        if modes is None:
            if len(self._modes_cache) >= 8:
                self._modes_cache.clear()
            modes = self._modes_cache[key] = modal_analysis(params, f)
        return modes

    # ------------------------------------------------------------------ setters
    def set_stiffness_factor(self, factor: float) -> None:
        """Set the uniform mesh stiffness factor (Table 2: 1.0 healthy, 0.8 cracked)."""
        self._change(stiffness_factor=factor)

    def set_mesh_factors(self, factors: Any) -> None:
        """Set the per-mesh stiffness factors (2N values, order of ``mesh_names``; a scalar sets all)."""
        self._change(mesh_factors=tuple(np.ravel(factors).tolist()))

    def set_crack(self, mesh: str = 'sun_planet_1', depth: float = 0.2,
                  onset_s: Optional[float] = None, growth_per_s: float = 0.0,
                  localized: bool = True, gear: str = 'planet',
                  contact_ratio: Optional[float] = None, shape: Optional[str] = None) -> None:
        """Inject a tooth crack (see :class:`gearbox_sim.faults.Crack`); ``onset_s`` None = now.

        ``contact_ratio`` and ``shape`` None: the mesh wave's (contact_ratio, mesh_wave).
        """
        onset = self.sim_time_s if onset_s is None else onset_s
        try:
            crack = faults.Crack(mesh=mesh, depth=float(depth), onset_s=float(onset),
                                 growth_per_s=float(growth_per_s), localized=bool(localized),
                                 gear=gear, shape=self._wave if shape is None else shape,
                                 contact_ratio=float(self._eps if contact_ratio is None
                                                     else contact_ratio))
        except (TypeError, ValueError) as exc:
            raise ValueError(f'bad crack value: {exc}') from None
        self._change(crack=crack)

    def clear_crack(self) -> None:
        """Remove the tooth crack."""
        self._change(crack=None)

    def set_backlash(self, enabled: bool, backlash_mm: Optional[float] = None) -> None:
        """Switch backlash on or off on every mesh; b in mm (eq 24)."""
        self._change(backlash_enabled=enabled,
                     backlash_mm=self._backlash_mm if backlash_mm is None else backlash_mm)

    def set_mesh_variation(self, amplitude: Optional[float] = None, wave: Optional[str] = None,
                           contact_ratio: Optional[float] = None) -> None:
        """Set the relative amplitude (0 ≤ a < 1), shape and contact ratio of the healthy mesh wave.

        A crack set before keeps its own shape and contact ratio.
        """
        cfg = self._config
        self._change(
            mesh_stiffness_variation=cfg.mesh_stiffness_variation if amplitude is None
            else amplitude, mesh_wave=cfg.mesh_wave if wave is None else wave,
            contact_ratio=cfg.contact_ratio if contact_ratio is None else contact_ratio)

    @property
    def mesh_stiffness_variation(self) -> float:
        """Relative amplitude a of the healthy mesh-stiffness variation."""
        return self._variation

    @property
    def mesh_wave(self) -> str:
        """Shape of the mesh-stiffness variation: 'rectangular' or 'cosine'."""
        return self._wave

    @property
    def contact_ratio(self) -> float:
        """Contact ratio ε of the rectangular mesh wave."""
        return self._eps

    def mesh_variation_factors(self, mesh_cycles: np.ndarray) -> FloatArray:
        """Return the healthy stiffness factors at these mesh cycles (ones when a = 0).

        Parameters
        ----------
        mesh_cycles : ndarray, shape (L,)
            Mesh periods elapsed (see :meth:`mesh_cycles_at`).

        Returns
        -------
        ndarray, shape (L, 2N)
            Factor of each mesh's stiffness at each time.
        """
        return faults.mesh_variation_factors(mesh_cycles, self._params, self._variation,
                                             self._wave, self._eps)

    def set_noise(self, noise_rel: float) -> None:
        """Set the relative sensor noise (0 = none)."""
        self._change(noise_rel=noise_rel)

    def set_torque(self, mean_torque_nm: Optional[float] = None,
                   torque_psd_nm2_per_hz: Optional[float] = None,
                   torque_band_hz: Optional[tuple[float, float]] = None) -> None:
        """Change the mean drive torque (N·m), the fluctuation's PSD (N²·m²/Hz) and/or its band (Hz)."""
        cfg = self._config
        self._change(
            mean_torque_nm=cfg.mean_torque_nm if mean_torque_nm is None else mean_torque_nm,
            torque_psd_nm2_per_hz=cfg.torque_psd_nm2_per_hz if torque_psd_nm2_per_hz is None
            else torque_psd_nm2_per_hz,
            torque_band_hz=cfg.torque_band_hz if torque_band_hz is None else torque_band_hz)

    @property
    def torque_psd_nm2_per_hz(self) -> float:
        """One-sided PSD S0 (N²·m²/Hz) of the sun-torque fluctuation."""
        return self._torque.psd_nm2_per_hz

    def torque_band_hz(self) -> tuple[float, float]:
        """Return (f_lo, f_hi) of the torque fluctuation produced at the current sample rate (Hz)."""
        return self._torque.effective_band_hz()

    def set_input_speed(self, input_speed_rpm: float) -> None:
        """Set the sun (input) speed (rpm)."""
        self._change(input_speed_rpm=input_speed_rpm)

    def set_sample_rate(self, sample_rate_hz: float) -> None:
        """Change the output rate (Hz); simulated time and state carry over."""
        self._change(sample_rate_hz=sample_rate_hz)

    def set_params(self, params: GearboxParams) -> None:
        """Replace the model parameters; the physical vibration state carries over.

        With a different number of planets the state restarts at static
        equilibrium, per-mesh factors reset to 1 and a crack on a mesh that no
        longer exists is refused.
        """
        if not isinstance(params, GearboxParams):
            raise ValueError('params must be a GearboxParams')
        same_n = params.n_planets == self._params.n_planets
        self._change(params=params, mesh_factors=self._config.mesh_factors if same_n else None)

    def _move_state(self, old: GearboxParams, theta: np.ndarray, omega: np.ndarray) -> None:
        """Carry the physical state (angles rad, velocities rad/s of model ``old``) over.

        It goes to the model now held; another number of planets restarts at equilibrium.
        """
        params = self._params
        same_n = params.n_planets == old.n_planets
        if not same_n:   # sun and carrier keep their angles; new planets start at 0
            turn = np.zeros(params.n_dof)
            turn[0], turn[-1] = self._turn[0], self._turn[-1]
            self._turn = turn
        self._set_basis(params)
        if same_n:
            M = mass_matrix(params)
            self._z = np.concatenate([self._phi.T @ M @ theta, self._phi.T @ M @ omega])
        else:
            self._z = self._equilibrium()
        self._last_z = self._z.copy()

    # ------------------------------------------------------------------ outputs
    def true_modes(self) -> tuple[FloatArray, FloatArray, list[str]]:
        """Return the ground truth of the current model.

        Returns
        -------
        freq_hz : ndarray, shape (N+1,)
            Natural frequencies (Hz) of the flexible modes, ascending, with the
            static mesh factors times the crack's time-averaged stiffness loss at the
            current time (exact for a non-localised crack).
        mesh_factors : ndarray, shape (2N,)
            Those effective factors.
        labels : list of str, length N+1+2N
            'mode_1_hz'.. then 'mesh_factor_<mesh>'.., one per value of
            concatenate([freq_hz, mesh_factors]).
        """
        f = self.effective_mesh_factors()
        # the eigen-solve only when the model changed (published each second)
        modes = self._modes(self._params, f)
        freq = modes.freq_hz[modes.flexible]
        freq = freq.copy()
        labels = ([f'mode_{i}_hz' for i in range(1, freq.size + 1)]
                  + [f'mesh_factor_{m}' for m in self.mesh_names])
        return freq, f, labels

    def effective_mesh_factors(self) -> FloatArray:
        """Return the 2N mesh factors true_modes() uses, shape (2N,).

        Static factors times the crack's time-averaged loss now (cheap: no eigen-solve).
        """
        f = self.mesh_factors.copy()
        if self._crack is not None:
            f *= self._crack.mean_mesh_factors(self.sim_time_s, self._params)
        return f

    def last_sample(self) -> tuple[FloatArray, FloatArray]:
        """Return (angle_rad, velocity_rad_s), shapes (N+2,), of every body at the last sample returned (rigid rotation removed)."""
        return self._physical(self._last_z)

    def rotation_velocity_rad_s(self) -> FloatArray:
        """Return the steady-rotation speeds (rad/s) of the bodies, shape (N+2,).

        The sun turns at input_speed_rpm, the others along the model's rigid-body mode φ0
        (carrier: sun/kinematic_ratios()[0]), which the equations of motion carry without
        any mesh force (eq 10: K φ0 = 0, C φ0 = 0).
        """
        w: FloatArray = self._speed_rpm * 2 * math.pi / 60 * self._rigid / self._rigid[0]
        return w

    def rotation_at(self, t_s: ArrayLike) -> FloatArray:
        """Return the steady-rotation angles (rad) at times ``t_s`` (s) from the last sample on.

        The vibration of :meth:`step` rides on top of it. Angles start at 0 at sim time 0
        and stay continuous through speed changes.

        Parameters
        ----------
        t_s : float or array_like, shape (L,)
            Simulated times (s).

        Returns
        -------
        ndarray, shape (L, N+2)
            Angle of each body at each time (rad).
        """
        dt = np.atleast_1d(np.asarray(t_s, dtype=float)) - self.sim_time_s
        return self._turn[None, :] + dt[:, None] * self.rotation_velocity_rad_s()[None, :]

    def last_rotation(self) -> tuple[FloatArray, FloatArray]:
        """Return (angle_rad, velocity_rad_s), shapes (N+2,), of the steady rotation at the last sample returned."""
        t_last = max(self._k - 1, 0) / self._fs
        return self.rotation_at(t_last)[0], self.rotation_velocity_rad_s()

    def contact_statistics(self, theta: ArrayLike) -> dict[str, Any]:
        """Measure the backlash use over body angles ``theta`` as :meth:`step` returns them.

        :func:`gearbox_sim.faults.contact_statistics` of the mesh deflections, the drive
        flank being the one the mean torque loads (a positive one if it is 0).

        Parameters
        ----------
        theta : array_like, shape (L, N+2)
            Noise-free body angles (rad).

        Returns
        -------
        dict
            As :func:`gearbox_sim.faults.contact_statistics` returns it.
        """
        G, _ = mesh_vectors(self._params)
        Km, _ = self._modal_km_cm(self.mesh_factors)
        unit = np.linalg.solve(Km, self._phi[0] - self._rigid[0] / self._rigid[-1] * self._phi[-1])
        sign = np.sign(self._W.T @ unit) * (1.0 if self._mean_torque >= 0 else -1.0)
        return faults.contact_statistics(np.asarray(theta) @ G.T, self.backlash_mm, self._fs, sign)

    def step(self, n_samples: int, input_torque_nm: Optional[ArrayLike] = None) -> FloatArray:
        """Simulate ``n_samples`` samples.

        Row i is the sample at time sim_time_s + i/sample_rate_hz; the state is
        carried to the next call, so consecutive blocks form one continuous record.

        Parameters
        ----------
        n_samples : int
            Number of samples L (≥ 0).
        input_torque_nm : array_like, shape (L,), optional
            Replaces the generated sun torque (N·m) of the samples *after* the current
            one (the current sample's torque is already fixed by the previous block);
            the load torque stays balanced to the mean.

        Returns
        -------
        ndarray, shape (L, N+4)
            One column per :attr:`channel_names`: time (s), input torque (N·m), body
            angles (rad, rigid rotation removed).
        """
        n = int(n_samples)
        if n != n_samples or n < 0:
            raise ValueError(f'n_samples must be a non-negative integer, got {n_samples!r}')
        t = (self._k + np.arange(n + 1)) / self._fs
        if input_torque_nm is None:
            u = self._mean_torque + self._torque.draw(n)
        else:
            u = np.asarray(input_torque_nm, dtype=float).ravel()
            if u.size != n or not np.all(np.isfinite(u)):
                raise ValueError(f'input_torque_nm needs {n} finite values, got {u.size}')
        u_all = np.concatenate([[self._u_prev], u])
        if n == 0:
            return np.empty((0, len(self.channel_names)))
        model = self._discretisation()
        q_c = -self.load_torque_nm * self._phi[-1]
        nm = self._phi.shape[1]
        theta = np.empty((n, self._params.n_dof))
        theta[0] = self._phi @ self._z[:nm]
        if self._needs_nonlinear(t[-1]):
            Z = self._run_nonlinear(model, t, u_all, q_c)
            theta[1:] = Z[:-1, :nm] @ self._phi.T
            self._last_z = Z[-2] if n > 1 else self._z.copy()
            self._z = Z[-1].copy()
        else:
            Y, self._last_z, self._z = model['linear'].run(self._z, self._u_prev, u, q_c)
            theta[1:] = Y[:-1]
        self._u_prev = u_all[-1]
        self._cycles = float(self.mesh_cycles_at(t[-1]))
        self._turn = self.rotation_at(t[-1])[0]
        self._k += n
        if self._noise_rel > 0:
            sd = theta.std(axis=0)
            theta = theta + self._noise_rel * sd * self._rng_noise.standard_normal(theta.shape)
        return np.column_stack([t[:-1], u_all[:-1], theta])

    # ------------------------------------------------------------------ internals
    def _set_basis(self, params: GearboxParams) -> None:
        """Flexible modes of the healthy model: the coordinates of the state."""
        modes = modal_analysis(params)
        self._phi = modes.shapes[:, modes.flexible]
        self._rigid = modes.shapes[:, modes.rigid][:, 0]
        G, _ = mesh_vectors(params)
        self._W = np.ascontiguousarray(self._phi.T @ G.T)   # (n, 2N): modal mesh vectors

    def _physical(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        n = self._phi.shape[1]
        return self._phi @ z[:n], self._phi @ z[n:]

    def _modal_km_cm(self, factors: ArrayLike) -> tuple[FloatArray, FloatArray]:
        p = self._params
        Km = self._phi.T @ stiffness_matrix(p, factors) @ self._phi
        Cm = self._phi.T @ damping_matrix(p, factors) @ self._phi
        return 0.5 * (Km + Km.T), 0.5 * (Cm + Cm.T)

    def _discretisation(self) -> dict[str, Any]:
        """Discrete-time matrices for the current model, cached per parameter set."""
        factors = self.mesh_factors
        edge_sub = self._edge_substeps()
        key = (self._params, self._fs, tuple(factors), self._max_omega_h, edge_sub)
        model = self._cache.get(key)
        if model is None:
            if len(self._cache) > 16:
                self._cache.clear()
            Km, Cm = self._modal_km_cm(factors)
            A, B = integrators.state_matrices(Km, Cm)
            h = 1.0 / self._fs
            w_max = math.sqrt(max(np.linalg.eigvalsh(Km)))
            n_sub = max(1, math.ceil(w_max * h / self._max_omega_h), edge_sub)
            E, P0, P1 = integrators.foh_matrices(A, B, h / n_sub)
            b_u = self._phi[0].copy()  # modal force per N·m on the sun
            C_out = np.hstack([self._phi, np.zeros_like(self._phi)])   # angles of the bodies
            model = {'linear': integrators.LinearFOH(A, B, b_u, h, C_out), 'P0': P0, 'P1': P1,
                     'ET': np.ascontiguousarray(E.T), 'P0T': np.ascontiguousarray(P0.T),
                     'P1T': np.ascontiguousarray(P1.T), 'n_sub': n_sub, 'b_u': b_u}
            self._cache[key] = model
        return model

    def _edge_substeps(self) -> int:
        """Return the substeps per sample that put EDGE_SUBSTEPS on every edge of a window.

        The windows are a rectangular wave's or crack's (0 without one): sampled more
        coarsely, the edges' harmonics alias.
        """
        crack = self._crack
        edges = ((self._variation > 0 and self._wave == 'rectangular')
                 or (crack is not None and crack.localized and crack.shape == 'rectangular'))
        if not edges:
            return 0
        edge_s = faults.EDGE_PERIODS / max(mesh_frequency_hz(self._params, self._speed_rpm), 1e-9)
        return math.ceil(EDGE_SUBSTEPS / (edge_s * self._fs))

    def _needs_nonlinear(self, t_end: float) -> bool:
        if self._backlash_on or self._variation > 0:  # backlash: also with b = 0
            return True
        return self._crack is not None and t_end >= self._crack.onset_s

    def _run_nonlinear(self, model: dict[str, Any], t: np.ndarray, u_all: FloatArray,
                       q_c: FloatArray) -> FloatArray:
        n_sub = model['n_sub']
        n = t.size - 1
        s = np.arange(n * n_sub + 1) / n_sub
        u_sub = np.interp(s, np.arange(n + 1), u_all)  # FOH input at the substeps
        m = self._params.n_meshes
        kf = np.ones((s.size, m))
        t_sub = t[0] + s / self._fs
        cycles = self.mesh_cycles_at(t_sub)
        if self._crack is not None:
            kf *= self._crack.mesh_factors(t_sub, self._params, cycles)
        if self._variation > 0:
            kf *= self.mesh_variation_factors(cycles)
        k_nom = self._params.mesh_stiffness * self.mesh_factors
        b = np.full(m, self.backlash_mm)
        sigma = np.where(b > 0, self._sigma_rel / np.where(b > 0, b, 1.0), 0.0)
        out = np.empty((n, self._z.size))
        z = self._z.copy()
        P0, P1 = model['P0'], model['P1']
        integrators.etd_run(z, model['ET'], model['P0T'], model['P1T'], P0 @ model['b_u'],
                            P1 @ model['b_u'], (P0 + P1) @ q_c, self._W, k_nom, u_sub, kf, b,
                            sigma, n_sub, out)
        return out

    def _equilibrium(self) -> FloatArray:
        """Return the static state under the mean torques (linear, or with backlash: meshes in contact)."""
        factors = self.mesh_factors
        Km, _ = self._modal_km_cm(factors)
        q = self._mean_torque * self._phi[0] - self.load_torque_nm * self._phi[-1]
        y = np.linalg.solve(Km, q)
        b = self.backlash_mm
        if b > 0:
            # Loaded meshes close their gap: deflections δ_lin + b·sign(δ_lin). That shift is
            # a rotation of the bodies (solvable exactly for equal planets), after which the
            # meshes carry the linear load; polish with the full eq 24.
            s = np.sign(np.round(self._W.T @ y, 15))
            shift = np.linalg.lstsq(self._W.T, b * s, rcond=None)[0]
            y = y + shift
            k = self._params.mesh_stiffness * factors
            sigma = self._sigma_rel / b

            def residual(yy: FloatArray) -> FloatArray:
                r: FloatArray = self._W @ (k * faults.backlash_function(self._W.T @ yy, b, sigma)) - q
                return r
            sol, _, ok, _ = scipy.optimize.fsolve(residual, y, xtol=1e-13, full_output=True)
            if ok == 1:
                y = sol
        return np.concatenate([y, np.zeros_like(y)])


def from_node_parameters(values: Mapping[str, Any]) -> GearboxSimulator:
    """Return a GearboxSimulator set up as gearbox_sim would be from these node parameters.

    ``values`` is a dict, e.g. a scenario's ``params``; names as in ``gearbox_sim --help``.
    Parameters of the node alone (pacing, clock, block size, joint-state output) and the
    crack are not used.
    """
    return GearboxSimulator.from_config(SimulatorConfig.from_parameters(
        {k: v for k, v in values.items() if not k.startswith('crack_')}))
