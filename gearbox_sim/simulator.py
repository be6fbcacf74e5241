"""Streaming simulator of the planetary gearbox: blocks of samples at a fixed rate (no ROS).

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
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike

from cm_base.arrays import FloatArray
from gearbox_sim import excitation, faults, integrators
from gearbox_sim.model import (GearboxParams, damping_matrix, dof_names, fault_frequencies_hz,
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
    params : GearboxParams
        The model (paper's Table 1 by default).
    sample_rate_hz : float
        Output sample rate (Hz), default 5 kHz; must exceed MIN_SAMPLES_PER_PERIOD ×
        the highest natural frequency.
    seed : int
        Seed of the torque-fluctuation and sensor-noise generators (deterministic output).
    mean_torque_nm : float
        Mean drive torque on the sun T_D (N·m); the carrier carries the balancing load.
    torque_psd_nm2_per_hz : float
        One-sided PSD S0 (N²·m²/Hz) of the broadband sun-torque fluctuation in its
        band (default 0.16: 20 N·m rms per sample at 5 kHz).
    torque_band_hz : (float, float)
        (f_lo, f_hi) of that band (Hz); f_hi = 0 (default) = up to fs/2.
    noise_rel : float
        Sensor noise on the body channels, standard deviation relative to the
        standard deviation of each channel over the block (0 = none).
    input_speed_rpm : float
        Sun (input) speed (rpm), ring fixed; sets the carrier speed
        f_c = f_s·Z_s/(Z_s+Z_r) and the mesh frequency f_m = Z_r·f_c that time a
        localised crack and the mesh wave. The vibration is that about this steady
        rotation, which is not in the outputs of :meth:`step`; :meth:`rotation_at`
        gives it (along the rigid-body mode) for joint angles.
    stiffness_factor : float
        Uniform mesh stiffness factor (paper Table 2: 0.8 = cracked).
    mesh_factors : array_like, shape (2N,), or None
        Per-mesh stiffness factors (order of :func:`mesh_names`), multiplying the
        uniform one.
    backlash_enabled : bool
        Backlash on every mesh, eq 24.
    backlash_mm : float
        Backlash b (mm) (paper: 0.1 mm).
    backlash_sigma_rel : float
        σ·b of eq 24 (tanh sharpness; transition width b/σ_rel).
    max_omega_h : float
        Accuracy knob of the nonlinear integrator: substeps are chosen so that
        ω_max·h_sub ≤ max_omega_h.
    mesh_stiffness_variation : float
        Relative amplitude a of the healthy mesh-stiffness variation at the mesh
        frequency (:func:`faults.mesh_variation_factors`: 1 + a·w, w of peak-to-peak
        2, mean 0); 0 (default, the paper's constant stiffness) keeps the model linear
        time-invariant (exact integrator).
    mesh_wave : str
        Shape w of that variation: 'rectangular' (default; alternating single and
        double tooth contact, smoothed edges) or 'cosine' (its fundamental only). A
        localised crack's loss takes the same shape.
    contact_ratio : float
        ε of the rectangular wave and of a crack's contact window
        (faults.CONTACT_RATIO_RANGE).
    """

    _crack: faults.Crack | None
    _z: FloatArray
    _last_z: FloatArray
    _phi: FloatArray
    _rigid: FloatArray
    _W: FloatArray
    _true_modes_cache: tuple[tuple[GearboxParams, bytes], FloatArray]

    def __init__(self, params: GearboxParams = GearboxParams(), sample_rate_hz: float = 5000.0,
                 seed: int = 0, mean_torque_nm: float = 100.0,
                 torque_psd_nm2_per_hz: float = excitation.DEFAULT_TORQUE_PSD,
                 torque_band_hz: Sequence[float] = (0.0, 0.0), noise_rel: float = 0.0,
                 input_speed_rpm: float = 1500.0, stiffness_factor: float = 1.0,
                 mesh_factors: ArrayLike | None = None, backlash_enabled: bool = False,
                 backlash_mm: float = 0.1, backlash_sigma_rel: float = faults.DEFAULT_SIGMA_REL,
                 max_omega_h: float = 0.1, mesh_stiffness_variation: float = 0.0,
                 mesh_wave: str = 'rectangular', contact_ratio: float = 1.6) -> None:
        params.validate()
        self._params = params
        self._fs = _positive('sample_rate_hz', sample_rate_hz)
        self._mean_torque = _finite('mean_torque_nm', mean_torque_nm)
        self._noise_rel = _nonneg('noise_rel', noise_rel)
        self._speed_rpm = _nonneg('input_speed_rpm', input_speed_rpm)
        self._uniform = _positive('stiffness_factor', stiffness_factor)
        self._per_mesh = self._check_mesh_factors(mesh_factors, params)
        self._backlash_on = bool(backlash_enabled)
        self._backlash_mm = _nonneg('backlash_mm', backlash_mm)
        self._sigma_rel = _positive('backlash_sigma_rel', backlash_sigma_rel)
        self._max_omega_h = _positive('max_omega_h', max_omega_h)
        self._variation = _fraction('mesh_stiffness_variation', mesh_stiffness_variation)
        self._wave, self._eps = faults.check_wave(mesh_wave, contact_ratio)
        self._crack = None
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._rng_torque = np.random.Generator(np.random.PCG64(seeds[0]))
        self._rng_noise = np.random.Generator(np.random.PCG64(seeds[1]))
        self._torque = excitation.TorqueFluctuation(self._rng_torque, self._fs,
                                                    torque_psd_nm2_per_hz, torque_band_hz)
        self._k: float = 0   # samples so far (fractional after a rate change)
        self._cycles = 0.0   # mesh periods elapsed at sim_time_s (integrated over speed changes)
        self._turn = np.zeros(params.n_dof)   # steady-rotation angles (rad) at sim_time_s
        self._cache: dict[tuple[Any, ...], dict[str, Any]] = {}
        self.check_sample_rate()
        integrators.warm_up()
        self._set_basis(params)
        self._z = self._equilibrium()
        self._u_prev = self._mean_torque
        self._last_z = self._z.copy()

    # ------------------------------------------------------------------ properties
    @property
    def params(self) -> GearboxParams:
        """The model."""
        return self._params

    @property
    def sample_rate_hz(self) -> float:
        """The output sample rate (Hz)."""
        return self._fs

    @property
    def sim_time_s(self) -> float:
        """Simulated time (s) of the next sample step() will return."""
        return self._k / self._fs

    @property
    def channel_names(self) -> list[str]:
        """The columns of :meth:`step`'s rows."""
        return ['time', 'input_torque'] + dof_names(self._params.n_planets)

    @property
    def mesh_names(self) -> list[str]:
        """The 2N mesh labels."""
        return mesh_names(self._params.n_planets)

    @property
    def mesh_factors(self) -> FloatArray:
        """Static stiffness factors of the 2N meshes (uniform × per-mesh; crack excluded)."""
        return self._uniform * self._per_mesh

    @property
    def crack(self) -> faults.Crack | None:
        """The tooth crack set, if any."""
        return self._crack

    @property
    def backlash_mm(self) -> float:
        """Active backlash (mm); 0 when backlash is disabled."""
        return self._backlash_mm if self._backlash_on else 0.0

    @property
    def backlash_enabled(self) -> bool:
        """Whether backlash is on."""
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
        """Return (angle_rad, velocity_rad_s) of every body at sim_time_s (no rigid rotation)."""
        return self._physical(self._z)

    @property
    def noise_rel(self) -> float:
        """Sensor noise relative to each channel's standard deviation."""
        return self._noise_rel

    @property
    def mean_torque_nm(self) -> float:
        """Mean drive torque on the sun (N·m)."""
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
        """Return the mesh periods elapsed at times ``t_s`` ≥ sim_time_s, at the current input speed."""
        f_m = mesh_frequency_hz(self._params, self._speed_rpm)
        cycles: FloatArray = self._cycles + f_m * (np.asarray(t_s, dtype=float) - self.sim_time_s)
        return cycles

    def frequencies_hz(self) -> dict[str, float]:
        """Return the mesh, carrier, sun and fault frequencies (Hz) at the input speed (ARCHITECTURE §5)."""
        return fault_frequencies_hz(self._params, self._speed_rpm)

    # ------------------------------------------------------------------ checks
    def check_sample_rate(self, sample_rate_hz: float | None = None,
                          params: GearboxParams | None = None,
                          mesh_factors: ArrayLike | None = None) -> None:
        """Raise ValueError if the sample rate is too low for the highest natural frequency."""
        fs = self._fs if sample_rate_hz is None else sample_rate_hz
        p = self._params if params is None else params
        f = self.mesh_factors if mesh_factors is None else mesh_factors
        f_max = float(np.max(modal_analysis(p, f).freq_hz))
        if fs < MIN_SAMPLES_PER_PERIOD * f_max:
            raise ValueError(f'sample_rate_hz {fs:g} too low: the highest mode is {f_max:.1f} Hz, '
                             f'needs at least {MIN_SAMPLES_PER_PERIOD * f_max:.0f} Hz')

    @staticmethod
    def _check_mesh_factors(mesh_factors: ArrayLike | None, params: GearboxParams) -> FloatArray:
        if mesh_factors is None:
            return np.ones(params.n_meshes)
        f = np.asarray(mesh_factors, dtype=float).ravel()
        if f.size == 1:
            f = np.full(params.n_meshes, f[0])
        if f.size != params.n_meshes:
            raise ValueError(f'mesh_factors needs {params.n_meshes} values (one per mesh), got {f.size}')
        if not np.all(np.isfinite(f)) or np.any(f <= 0):
            raise ValueError(f'mesh stiffness factors must be positive, got {f.tolist()}')
        return f

    # ------------------------------------------------------------------ setters
    def set_stiffness_factor(self, factor: float) -> None:
        """Set the uniform mesh stiffness factor (Table 2: 1.0 healthy, 0.8 cracked)."""
        f = _positive('stiffness_factor', factor)
        self.check_sample_rate(mesh_factors=f * self._per_mesh)
        self._uniform = f

    def set_mesh_factors(self, factors: ArrayLike) -> None:
        """Set the per-mesh stiffness factors (2N values, order of ``mesh_names``; a scalar sets all)."""
        f = self._check_mesh_factors(factors, self._params)
        self.check_sample_rate(mesh_factors=self._uniform * f)
        self._per_mesh = f

    def set_crack(self, mesh: str = 'sun_planet_1', depth: float = 0.2,
                  onset_s: float | None = None, growth_per_s: float = 0.0,
                  localized: bool = True, gear: str = 'planet',
                  contact_ratio: float | None = None, shape: str | None = None) -> None:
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
        self._crack = crack.validate(self._params.n_planets)

    def clear_crack(self) -> None:
        """Remove the tooth crack."""
        self._crack = None

    def set_backlash(self, enabled: bool, backlash_mm: float | None = None) -> None:
        """Switch backlash on/off on every mesh; b in mm (eq 24)."""
        b = self._backlash_mm if backlash_mm is None else _nonneg('backlash_mm', backlash_mm)
        self._backlash_on = bool(enabled)
        self._backlash_mm = b

    def set_mesh_variation(self, amplitude: float | None = None, wave: str | None = None,
                           contact_ratio: float | None = None) -> None:
        """Set the relative amplitude (0 ≤ a < 1), shape and contact ratio of the healthy mesh wave.

        A crack set before keeps its own shape and contact ratio.
        """
        a = self._variation if amplitude is None else _fraction('mesh_stiffness_variation',
                                                                   amplitude)
        w, e = faults.check_wave(self._wave if wave is None else wave,
                                 self._eps if contact_ratio is None else contact_ratio)
        self._variation, self._wave, self._eps = a, w, e

    @property
    def mesh_stiffness_variation(self) -> float:
        """Relative amplitude of the healthy mesh wave."""
        return self._variation

    @property
    def mesh_wave(self) -> str:
        """Shape of the healthy mesh wave."""
        return self._wave

    @property
    def contact_ratio(self) -> float:
        """Contact ratio ε of the mesh wave."""
        return self._eps

    def mesh_variation_factors(self, mesh_cycles: ArrayLike) -> FloatArray:
        """Return the healthy stiffness factors (len, 2N) at these mesh cycles (ones when a = 0)."""
        return faults.mesh_variation_factors(mesh_cycles, self._params, self._variation,
                                             self._wave, self._eps)

    def set_noise(self, noise_rel: float) -> None:
        """Set the sensor noise relative to each channel's standard deviation."""
        self._noise_rel = _nonneg('noise_rel', noise_rel)

    def set_torque(self, mean_torque_nm: float | None = None,
                   torque_psd_nm2_per_hz: float | None = None,
                   torque_band_hz: Sequence[float] | None = None) -> None:
        """Change the mean drive torque (N·m), the fluctuation's PSD (N²·m²/Hz), its band (Hz)."""
        t = self._mean_torque if mean_torque_nm is None else _finite('mean_torque_nm', mean_torque_nm)
        self._torque.set(torque_psd_nm2_per_hz, torque_band_hz)
        self._mean_torque = t

    @property
    def torque_psd_nm2_per_hz(self) -> float:
        """One-sided PSD of the torque fluctuation (N²·m²/Hz)."""
        return self._torque.psd_nm2_per_hz

    def torque_band_hz(self) -> tuple[float, float]:
        """Return (f_lo, f_hi) of the torque fluctuation produced at the current rate (Hz)."""
        return self._torque.effective_band_hz()

    def set_input_speed(self, input_speed_rpm: float) -> None:
        """Set the sun (input) speed (rpm)."""
        self._speed_rpm = _nonneg('input_speed_rpm', input_speed_rpm)

    def set_sample_rate(self, sample_rate_hz: float) -> None:
        """Change the output rate (Hz); simulated time and state carry over."""
        fs = _positive('sample_rate_hz', sample_rate_hz)
        self.check_sample_rate(sample_rate_hz=fs)
        self._torque.set(sample_rate_hz=fs)
        t = self.sim_time_s
        self._fs = fs
        self._k = t * fs  # may be fractional: time stays continuous

    def set_params(self, params: GearboxParams) -> None:
        """Replace the model parameters; the physical vibration state carries over.

        With a different number of planets the state restarts at static
        equilibrium, per-mesh factors reset to 1 and a crack on a mesh that no
        longer exists is refused.
        """
        if not isinstance(params, GearboxParams):
            raise ValueError('params must be a GearboxParams')
        params.validate()
        same_n = params.n_planets == self._params.n_planets
        per_mesh = self._per_mesh if same_n else np.ones(params.n_meshes)
        self.check_sample_rate(params=params, mesh_factors=self._uniform * per_mesh)
        if self._crack is not None:
            self._crack.validate(params.n_planets)
        theta, omega = self._physical(self._z)
        if not same_n:   # sun and carrier keep their angles; new planets start at 0
            turn = np.zeros(params.n_dof)
            turn[0], turn[-1] = self._turn[0], self._turn[-1]
            self._turn = turn
        self._params, self._per_mesh = params, per_mesh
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
            Natural frequencies (Hz) of the flexible modes, ascending, with the static
            mesh factors times the crack's time-averaged stiffness loss at the current
            time (exact for a non-localised crack).
        mesh_factors : ndarray, shape (2N,)
            Those effective factors.
        labels : list of str
            'mode_1_hz'.. then 'mesh_factor_<mesh>'.., one per value of
            concatenate([freq_hz, mesh_factors]).
        """
        f = self.effective_mesh_factors()
        # the eigen-solve only when the model changed (published each second, ~0.7 ms)
        key = (self._params, f.tobytes())
        cached = getattr(self, '_true_modes_cache', None)
        if cached is not None and cached[0] == key:
            freq = cached[1]
        else:
            modes = modal_analysis(self._params, f)
            freq = modes.freq_hz[modes.flexible]
            self._true_modes_cache = (key, freq)
        freq = freq.copy()
        labels = ([f'mode_{i}_hz' for i in range(1, freq.size + 1)]
                  + [f'mesh_factor_{m}' for m in self.mesh_names])
        return freq, f, labels

    def effective_mesh_factors(self) -> FloatArray:
        """Return the 2N mesh factors true_modes() uses.

        Static factors times the crack's time-averaged loss now (cheap: no eigen-solve).
        """
        f = self.mesh_factors.copy()
        if self._crack is not None:
            f *= self._crack.mean_mesh_factors(self.sim_time_s, self._params)
        return f

    def last_sample(self) -> tuple[FloatArray, FloatArray]:
        """Return (angle_rad, velocity_rad_s) of every body at the last sample (no rigid rotation)."""
        return self._physical(self._last_z)

    def rotation_velocity_rad_s(self) -> FloatArray:
        """Return the steady-rotation speeds (rad/s) of the bodies, shape (N+2,).

        The sun at input_speed_rpm, the others along the model's rigid-body mode φ0
        (carrier: sun/kinematic_ratios()[0]), which the equations of motion carry without
        any mesh force (eq 10: K φ0 = 0, C φ0 = 0).
        """
        speeds: FloatArray = self._speed_rpm * 2 * math.pi / 60 * self._rigid / self._rigid[0]
        return speeds

    def rotation_at(self, t_s: ArrayLike) -> FloatArray:
        """Return the steady-rotation angles (rad), shape (len(t_s), N+2), at times ``t_s``.

        From the last sample on; the vibration of :meth:`step` rides on top of it. Angles
        start at 0 at sim time 0 and stay continuous through speed changes.
        """
        dt = np.atleast_1d(np.asarray(t_s, dtype=float)) - self.sim_time_s
        return self._turn[None, :] + dt[:, None] * self.rotation_velocity_rad_s()[None, :]

    def last_rotation(self) -> tuple[FloatArray, FloatArray]:
        """Return (angle_rad, velocity_rad_s) of the steady rotation at the last sample."""
        t_last = max(self._k - 1, 0) / self._fs
        return self.rotation_at(t_last)[0], self.rotation_velocity_rad_s()

    def contact_statistics(self, theta: ArrayLike) -> dict[str, Any]:
        """Measure the backlash use over body angles ``theta`` (L, N+2) as :meth:`step` gives.

        Noise-free angles: :func:`gearbox_sim.faults.contact_statistics` of the mesh
        deflections, the drive flank being the one the mean torque loads (a positive one
        if it is 0).
        """
        G, _ = mesh_vectors(self._params)
        Km, _ = self._modal_km_cm(self.mesh_factors)
        unit = np.linalg.solve(Km, self._phi[0] - self._rigid[0] / self._rigid[-1] * self._phi[-1])
        sign = np.sign(self._W.T @ unit) * (1.0 if self._mean_torque >= 0 else -1.0)
        return faults.contact_statistics(np.asarray(theta) @ G.T, self.backlash_mm, self._fs, sign)

    def step(self, n_samples: int, input_torque_nm: ArrayLike | None = None) -> FloatArray:
        """Simulate ``n_samples`` samples.

        Row i is the sample at time sim_time_s + i/sample_rate_hz; the state is
        carried to the next call, so consecutive blocks form one continuous record.

        Parameters
        ----------
        n_samples : int
            Samples to produce, ≥ 0.
        input_torque_nm : array_like, shape (n_samples,), optional
            Replaces the generated sun torque (N·m) of the samples *after* the current
            one (the current sample's torque is already fixed by the previous block);
            the load torque stays balanced to the mean.

        Returns
        -------
        ndarray, shape (n_samples, len(channel_names))
            time (s), input torque (N·m), body angles (rad).
        """
        n = int(n_samples)
        if n != n_samples or n < 0:
            raise ValueError(f'n_samples must be a non-negative integer, got {n_samples!r}')
        t = np.asarray((self._k + np.arange(n + 1)) / self._fs, dtype=np.float64)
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
        """Count the substeps per sample that put EDGE_SUBSTEPS on every edge of the wave.

        Of a rectangular wave or crack window (0 without one): sampled more coarsely, the
        edges' harmonics alias.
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

    def _run_nonlinear(self, model: dict[str, Any], t: FloatArray, u_all: FloatArray,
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


# Node parameters that are GearboxSimulator arguments of the same name.
_SAME_NAME = ('sample_rate_hz', 'seed', 'mean_torque_nm', 'torque_psd_nm2_per_hz', 'noise_rel',
              'input_speed_rpm', 'mesh_factors', 'backlash_enabled', 'backlash_mm',
              'mesh_stiffness_variation', 'mesh_wave', 'contact_ratio')


def from_node_parameters(values: Mapping[str, Any]) -> GearboxSimulator:
    """Build a GearboxSimulator as gearbox_sim would from these node parameters.

    ``values``: a dict, e.g. a scenario's ``params``; names as in ``gearbox_sim --help``.
    Parameters of the node alone (pacing, clock, block size, joint-state output) and the
    crack are not used.
    """
    from dataclasses import fields
    model = {f.name: values[f.name] for f in fields(GearboxParams) if f.name in values}
    kw: dict[str, Any] = {name: values[name] for name in _SAME_NAME if name in values}
    if 'mesh_stiffness_factor' in values:
        kw['stiffness_factor'] = values['mesh_stiffness_factor']
    if 'torque_band_low_hz' in values or 'torque_band_high_hz' in values:
        kw['torque_band_hz'] = (values.get('torque_band_low_hz', 0.0),
                                values.get('torque_band_high_hz', 0.0))
    return GearboxSimulator(GearboxParams(**model), **kw)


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
