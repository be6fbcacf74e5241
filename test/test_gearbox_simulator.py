"""GearboxSimulator: streaming blocks, FRF against time domain, integrators against an
independent solve_ivp reference (backlash, time-varying crack stiffness), faults, setters."""
import numpy as np
import pytest
import scipy.signal

from gearbox_sim.model import (GearboxParams, frf, mass_matrix, mesh_frequency_hz, mesh_vectors,
                               modal_analysis, stiffness_matrix)
from gearbox_sim.reference import reference_run
from gearbox_sim.simulator import GearboxSimulator, from_node_parameters

PAPER = GearboxParams()


def rigid_mode(p):
    return modal_analysis(p).shapes[:, 0]


def rel_rms(a, ref):
    return np.sqrt(np.mean((a - ref) ** 2)) / np.sqrt(np.mean((ref - ref.mean(0)) ** 2))


def test_channels_time_and_continuity():
    sim = GearboxSimulator(sample_rate_hz=5000.0)
    assert sim.channel_names == ['time', 'input_torque', 'sun', 'planet_1', 'planet_2',
                                 'planet_3', 'carrier']
    a = sim.step(250)
    b = sim.step(100)
    assert a.shape == (250, 7) and b.shape == (100, 7)
    t = np.concatenate([a[:, 0], b[:, 0]])
    np.testing.assert_allclose(np.diff(t), 1 / 5000.0, rtol=1e-9)
    assert t[0] == 0.0 and sim.sim_time_s == pytest.approx(350 / 5000.0)
    assert sim.step(0).shape == (0, 7)


def test_deterministic_per_seed_and_independent_of_block_size():
    one = GearboxSimulator(seed=7).step(3000)
    parts = GearboxSimulator(seed=7)
    blocks = np.vstack([parts.step(n) for n in (1, 999, 1000, 500, 500)])
    np.testing.assert_allclose(blocks, one, rtol=1e-10, atol=1e-16)
    np.testing.assert_array_equal(GearboxSimulator(seed=7).step(3000), one)
    assert not np.allclose(GearboxSimulator(seed=8).step(3000)[:, 1], one[:, 1])


def test_rigid_rotation_removed_and_static_start():
    sim = GearboxSimulator(torque_psd_nm2_per_hz=0.0, mean_torque_nm=250.0)
    out = sim.step(500)
    theta = out[:, 2:]
    M = mass_matrix(PAPER)
    np.testing.assert_allclose(theta @ M @ rigid_mode(PAPER), 0, atol=1e-18)
    # the load balances the drive in the rigid mode
    phi0 = rigid_mode(PAPER)
    assert 250.0 * phi0[0] - sim.load_torque_nm * phi0[-1] == pytest.approx(0, abs=1e-9)
    # starts at, and stays at, the static deflection of K Θ = F (least-squares solve)
    F = np.zeros(5)
    F[0], F[-1] = 250.0, -sim.load_torque_nm
    static = np.linalg.lstsq(stiffness_matrix(PAPER), F, rcond=None)[0]
    static -= (static @ M @ phi0) * phi0
    np.testing.assert_allclose(theta, np.broadcast_to(static, theta.shape), rtol=1e-9)


def test_load_torque_balances_the_rigid_mode_with_either_radii():
    for radii, ratio in (('paper', 2 * 92.5 * np.cos(np.radians(24.6)) / 40.5),
                         ('base', 2 * 92.5 / 40.5)):
        sim = GearboxSimulator(GearboxParams(radii=radii), mean_torque_nm=120.0)
        assert sim.load_torque_nm / 120.0 == pytest.approx(ratio, rel=1e-9)
        out = sim.step(2000)
        p = sim.params
        assert np.all(np.abs(out[:, 2:] @ mass_matrix(p) @ rigid_mode(p)) < 1e-18)


def _harmonic(x, t, w):
    """Complex amplitude X of x ≈ c + Re(X e^{iωt}) by least squares."""
    A = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
    coef = np.linalg.lstsq(A, x, rcond=None)[0]
    return coef[1] - 1j * coef[2]


@pytest.mark.parametrize('params,factors', [
    (PAPER, None),
    (GearboxParams(damping_model='mesh', mesh_damping=0.02), [0.8, 1, 1, 1, 0.9, 1]),
])
def test_sinusoid_steady_state_matches_frf(params, factors):
    fs, amp, t0 = 10000.0, 5.0, 50.0
    w0 = modal_analysis(params, factors).omega0_rad_s
    for w in (600.0, w0[3], 1300.0, w0[4], 2200.0):
        sim = GearboxSimulator(params, sample_rate_hz=fs, mean_torque_nm=t0, torque_psd_nm2_per_hz=0,
                               mesh_factors=factors)
        n = int(2.0 * fs)
        t = np.arange(1, n + 1) / fs
        out = sim.step(n, input_torque_nm=t0 + amp * np.cos(w * t))
        keep = out[:, 0] >= 1.5   # transients decayed (e^{-15} at γ = 10 1/s)
        H = frf(params, w, factors)[0][:, 0] * amp
        for body in range(params.n_dof):
            X = _harmonic(out[keep, 2 + body], out[keep, 0], w)
            if abs(H[body]) > 1e-3 * np.abs(H).max():
                assert abs(X - H[body]) <= 0.01 * abs(H[body]), (w, body, X, H[body])


def test_broadband_input_gives_the_frf():
    fs = 5000.0
    sim = GearboxSimulator(sample_rate_hz=fs, torque_psd_nm2_per_hz=1.0, seed=3)
    out = sim.step(int(40 * fs))
    f, pxy = scipy.signal.csd(out[:, 1], out[:, 2], fs=fs, nperseg=8192)
    _, pxx = scipy.signal.welch(out[:, 1], fs=fs, nperseg=8192)
    band = (f > 100) & (f < 300)
    H = frf(PAPER, 2 * np.pi * f[band])[:, 0, 0]
    err = np.abs(pxy[band] / pxx[band] - H) / np.abs(H)
    assert np.median(err) < 0.05


def _sun_std(fs, seeds, seconds):
    """Std (rad) of the sun's vibration over ``seconds`` per seed, after 1 s of settling."""
    out = []
    for seed in seeds:
        sim = GearboxSimulator(sample_rate_hz=fs, seed=seed)
        sim.step(int(fs))
        acc = n = 0
        for _ in range(int(seconds / 20)):
            x = sim.step(int(20 * fs))[:, 2]
            acc, n = acc + np.sum((x - x.mean()) ** 2), n + x.size
        out.append(np.sqrt(acc / n))
    return np.array(out)


def test_torque_psd_gives_the_same_vibration_at_every_sample_rate():
    # the sun's vibration std under the default PSD at 5 and 20 kHz, 8 seeds x 200 s each
    # (one seed's 200 s scatter by ~1.5 %: the mean of 8 by ~0.5 %)
    std = {fs: _sun_std(fs, range(8), 200.0).mean() for fs in (5000.0, 20000.0)}
    assert abs(std[5000.0] / std[20000.0] - 1) < 0.03, std
    # and each is the analytic response, sigma^2 = int S0 |H_ss|^2 sinc^4(f/fs) df (the
    # first-order hold of the samples lowers the continuous torque's PSD by sinc^4)
    for fs, measured in std.items():
        f = np.linspace(0.01, fs / 2, 200001)
        H = frf(PAPER, 2 * np.pi * f)[:, 0, 0]
        expect = np.sqrt(np.trapezoid(0.16 * np.abs(H) ** 2 * np.sinc(f / fs) ** 4, f))
        assert abs(measured / expect - 1) < 0.025, (fs, measured, expect)


@pytest.mark.parametrize('fs', [5000.0, 20000.0])
@pytest.mark.parametrize('band', [(0.0, 0.0), (50.0, 400.0)], ids=['to_nyquist', '50-400Hz'])
def test_input_torque_welch_psd_is_the_set_level(fs, band):
    s0 = 0.5
    sim = GearboxSimulator(sample_rate_hz=fs, seed=11, mean_torque_nm=80.0,
                           torque_psd_nm2_per_hz=s0, torque_band_hz=band)
    u = np.concatenate([sim.step(int(50 * fs))[:, 1] for _ in range(4)])   # 200 s
    assert u.mean() == pytest.approx(80.0, abs=0.5)
    # resolution fs/nperseg = 4.9 Hz; ~4000 averages give ~1.6 % per bin, 0.7 % per 5 bins
    f, pxx = scipy.signal.welch(u, fs=fs, nperseg=int(fs / 5000 * 1024))
    lo, hi = sim.torque_band_hz()
    edge = 15.0   # FIR edges (10 Hz wide) and the Hann leakage of the Welch window
    inner = (f > max(lo + edge, 2.0)) & (f < hi - edge)
    level = pxx[inner]
    level = level[:level.size // 5 * 5].reshape(-1, 5).mean(axis=1)
    assert np.all(np.abs(level / s0 - 1) < 0.05), (level / s0).round(3)
    assert abs(pxx[inner].mean() / s0 - 1) < 0.01
    if hi < fs / 2:   # the stop band: 60 dB down (below 10 Hz Welch's per-segment
        # mean removal leaks the band's power into the first bins)
        outside = ((f > 10.0) & (f < lo - edge)) | (f > hi + edge)
        assert np.all(pxx[outside] < 1e-3 * s0), pxx[outside].max()


def test_torque_band_is_validated_and_follows_the_rate():
    with pytest.raises(ValueError, match='torque band'):
        GearboxSimulator(torque_band_hz=(400.0, 300.0))
    with pytest.raises(ValueError, match='torque_psd'):
        GearboxSimulator(torque_psd_nm2_per_hz=-1.0)
    sim = GearboxSimulator(sample_rate_hz=5000.0, torque_band_hz=(0.0, 4000.0))
    assert sim.torque_band_hz() == (0.0, 2500.0)       # cut at the Nyquist frequency
    sim.set_sample_rate(10000.0)
    assert sim.torque_band_hz() == (0.0, 4000.0)
    sim.set_torque(torque_band_hz=(2000.0, 0.0))
    with pytest.raises(ValueError, match='torque band'):
        sim.set_sample_rate(4000.0)                     # the band would be empty
    assert sim.sample_rate_hz == 10000.0 and sim.torque_band_hz() == (2000.0, 5000.0)
    assert sim.step(100).shape == (100, 7)


@pytest.mark.parametrize('params', [PAPER, GearboxParams(damping_model='mesh'),   # overdamped
                                    GearboxParams(n_planets=5)])
def test_nonlinear_integrator_with_zero_backlash_equals_linear(params):
    lin = GearboxSimulator(params, sample_rate_hz=10000.0, seed=2).step(4000)
    sim = GearboxSimulator(params, sample_rate_hz=10000.0, seed=2, backlash_enabled=True,
                           backlash_mm=0.0)
    assert sim._needs_nonlinear(0.0)
    nl = sim.step(4000)
    np.testing.assert_allclose(nl, lin, rtol=0, atol=1e-10 * np.abs(lin[:, 2:]).max())


def test_backlash_integrator_against_solve_ivp():
    # light load, strong fluctuation: meshes lose contact part of the time (rattle)
    sim = GearboxSimulator(sample_rate_hz=10000.0, mean_torque_nm=20.0, torque_psd_nm2_per_hz=0.72,
                           backlash_enabled=True, backlash_mm=0.1, seed=3)
    sim.step(200)
    u = 20.0 * (1 + 3.0 * np.random.default_rng(1).standard_normal(300))
    ref, _ = reference_run(sim, u)
    out = sim.step(300, input_torque_nm=u)[:, 2:]
    G, _ = mesh_vectors(PAPER)
    assert np.mean(np.abs(ref @ G.T) < 0.1) > 0.05   # really in the gap part of the time
    assert rel_rms(out, ref) < 5e-3


def test_backlash_changes_the_response():
    kw = dict(sample_rate_hz=5000.0, mean_torque_nm=20.0, torque_psd_nm2_per_hz=1.44, seed=4)
    lin = GearboxSimulator(**kw).step(5000)
    bl = GearboxSimulator(backlash_enabled=True, backlash_mm=0.1, **kw).step(5000)
    np.testing.assert_array_equal(lin[:, 1], bl[:, 1])
    assert rel_rms(bl[:, 2:], lin[:, 2:]) > 0.1


@pytest.mark.parametrize('wave', ['rectangular', 'cosine'])
def test_localized_crack_against_solve_ivp(wave):
    # time-varying stiffness: the cracked tooth's windows on top of the healthy mesh wave
    sim = GearboxSimulator(sample_rate_hz=10000.0, mean_torque_nm=500.0, torque_psd_nm2_per_hz=2.0,
                           input_speed_rpm=3000.0, seed=5, mesh_stiffness_variation=0.1,
                           mesh_wave=wave)
    sim.set_crack(mesh='sun_planet_2', depth=0.5, onset_s=0.0)
    # the window on planet 2's sun mesh comes every 35/f_m = 33 ms, on its ring mesh
    # 16.5 ms after: 40 ms see both meshes hit
    u = 500.0 * (1 + 0.2 * np.random.default_rng(2).standard_normal(400))
    ref, _ = reference_run(sim, u)
    out = sim.step(400, input_torque_nm=u)[:, 2:]
    assert rel_rms(out, ref) < 2e-3


def test_localized_crack_repeats_at_fault_frequency():
    # steady torque: a healthy gearbox stays at its static deflection; a cracked tooth
    # kicks it once per planet revolution relative to the carrier (f_m / Z_p)
    kw = dict(sample_rate_hz=5000.0, torque_psd_nm2_per_hz=0.0, mean_torque_nm=500.0,
              input_speed_rpm=1500.0)
    healthy = GearboxSimulator(**kw).step(15000)[:, 2:]
    assert np.ptp(healthy, axis=0).max() < 1e-15
    sim = GearboxSimulator(**kw)
    sim.set_crack(mesh='sun_planet_1', depth=0.3, onset_s=0.0)
    x = sim.step(15000)[5000:, 3]   # planet 1, after 1 s
    f_fault = sim.crack.fault_frequency_hz(PAPER, mesh_frequency_hz(PAPER, 1500.0))
    assert f_fault == pytest.approx(sim.frequencies_hz()['planet_fault_hz'])
    power = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size))) ** 2
    f = np.fft.rfftfreq(x.size, 1 / 5000.0)
    # the power sits on the harmonics k·f_fault (within the Hann main lobe, ±2 bins)
    on_harmonics = np.abs(f / f_fault - np.round(f / f_fault)) * f_fault <= 2 * (f[1] - f[0])
    assert power[on_harmonics].sum() > 0.99 * power.sum()
    assert on_harmonics.mean() < 0.3


def _line_power(x, fs):
    """Hann-windowed power spectrum and the power within 1 Hz of a frequency."""
    power = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size))) ** 2
    f = np.fft.rfftfreq(x.size, 1 / fs)
    return power, lambda fc: power[np.abs(f - fc) <= 1.0].sum()


@pytest.mark.parametrize('gear,mesh,channel,spacing', [
    # a sun tooth meets the N sun meshes in turn: f_m ± k·N f_m/Z_s (58.93 Hz), at the sun
    ('sun', 'sun_planet_1', 2, 'sun_fault_hz'),
    # a planet tooth meets its sun and its ring mesh half a turn apart (Z_p odd: half a
    # mesh period out of phase), so the odd k of f_m/Z_p cancel: f_m ± k·2f_m/Z_p (30.3 Hz)
    ('planet', 'sun_planet_1', 3, 'planet_pair_hz'),
])
@pytest.mark.parametrize('wave', ['rectangular', 'cosine'])
def test_crack_gives_sidebands_of_the_mesh_frequency(gear, mesh, channel, spacing, wave):
    fs = 5000.0
    kw = dict(sample_rate_hz=fs, torque_psd_nm2_per_hz=0.0, mean_torque_nm=500.0,
              input_speed_rpm=1500.0, mesh_stiffness_variation=0.1, mesh_wave=wave)
    ratio = {}
    for cracked in (False, True):
        sim = GearboxSimulator(**kw)
        if cracked:
            sim.set_crack(mesh=mesh, gear=gear, depth=0.3, onset_s=0.0)
        x = sim.step(15000)[5000:, channel]
        power, line = _line_power(x, fs)
        fr = sim.frequencies_hz()
        f_m = fr['mesh_hz']
        df = 2 * fr['planet_fault_hz'] if spacing == 'planet_pair_hz' else fr[spacing]
        assert line(f_m) > 1e-3 * power.sum() or cracked   # healthy: the mesh line dominates
        ratio[cracked] = [(line(f_m - k * df) + line(f_m + k * df)) / line(f_m) for k in (1, 2)]
    # cracked: 1.3e-3 .. 1.9e-2 of the f_m line (deterministic: no torque noise)
    assert max(ratio[False]) < 1e-6 and min(ratio[True]) > 3e-4, ratio


def test_planet_crack_reaches_both_meshes():
    # both meshes of planet 1 lose stiffness, and at the planet the odd lines f_m ± f_m/Z_p
    # cancel (2e-5 of f_m against 9e-3 for the even ones): a window on the sun mesh alone
    # could not do that, so the ring window is there, half a mesh period out of phase
    fs = 5000.0
    sim = GearboxSimulator(sample_rate_hz=fs, torque_psd_nm2_per_hz=0.0, mean_torque_nm=500.0,
                           input_speed_rpm=1500.0, mesh_stiffness_variation=0.1)
    sim.set_crack(mesh='sun_planet_1', depth=0.3, onset_s=0.0)
    cycles = sim.mesh_cycles_at(np.arange(0, 0.2, 1e-5))
    k = sim.crack.mesh_factors(np.arange(0, 0.2, 1e-5), sim.params, cycles)
    assert k[:, 0].min() == pytest.approx(0.7) and k[:, 3].min() == pytest.approx(0.7)
    _, line = _line_power(sim.step(15000)[5000:, 3], fs)
    f_m, f_p = sim.frequencies_hz()['mesh_hz'], sim.frequencies_hz()['planet_fault_hz']
    both = (line(f_m - f_p) + line(f_m + f_p)) / (line(f_m - 2 * f_p) + line(f_m + 2 * f_p))
    assert both < 0.1, both


@pytest.mark.parametrize('eps', [1.4, 1.6])
def test_healthy_rectangular_wave_drives_mesh_harmonics(eps):
    fs = 5000.0
    amp = {}
    for wave in ('rectangular', 'cosine'):
        sim = GearboxSimulator(sample_rate_hz=fs, torque_psd_nm2_per_hz=0.0, mean_torque_nm=500.0,
                               input_speed_rpm=1500.0, mesh_stiffness_variation=0.1,
                               mesh_wave=wave, contact_ratio=eps)
        out = sim.step(15000)[5000:]
        w_m = 2 * np.pi * sim.frequencies_hz()['mesh_hz']
        amp[wave] = [abs(_harmonic(out[:, 2], out[:, 0], k * w_m)) for k in (1, 2)]
    # the sun at 2 f_m (1061 Hz): several % of the f_m line with a rectangular wave
    # (6.3 % at ε = 1.6), a parametric by-product (0.25 %) with the cosine
    assert amp['rectangular'][1] > 0.03 * amp['rectangular'][0], amp
    assert amp['cosine'][1] < 0.01 * amp['cosine'][0], amp


def test_uniform_crack_equals_mesh_factor():
    kw = dict(sample_rate_hz=10000.0, seed=6)
    a = GearboxSimulator(mesh_factors=[0.8, 1, 1, 1, 1, 1], **kw)
    b = GearboxSimulator(**kw)
    b.set_crack(mesh='sun_planet_1', depth=0.2, onset_s=0.0, localized=False)
    b._z = a._z.copy()   # same (cracked) static start
    ya, yb = a.step(3000), b.step(3000)
    assert rel_rms(yb[:, 2:], ya[:, 2:]) < 2e-3
    np.testing.assert_allclose(b.true_modes()[0], a.true_modes()[0], rtol=1e-12)


def test_true_modes_follow_stiffness_changes():
    sim = GearboxSimulator()
    freq, factors, labels = sim.true_modes()
    np.testing.assert_allclose(2 * np.pi * freq, [950.6, 950.6, 1052.1, 1570.1], rtol=1e-4)
    assert labels[:4] == ['mode_1_hz', 'mode_2_hz', 'mode_3_hz', 'mode_4_hz']
    assert labels[4:] == [f'mesh_factor_{m}' for m in sim.mesh_names]
    assert len(labels) == freq.size + factors.size
    sim.set_stiffness_factor(0.8)
    w = 2 * np.pi * sim.true_modes()[0]
    np.testing.assert_allclose(w[[0, 2]], [850.2, 941.0], rtol=1e-4)
    sim.set_mesh_factors([1, 1, 1, 0.5, 1, 1])
    freq, factors, _ = sim.true_modes()
    np.testing.assert_allclose(factors, [0.8, 0.8, 0.8, 0.4, 0.8, 0.8])
    assert freq[0] < freq[1]   # the planet pair split
    sim.step(10)


def test_bad_values_are_refused_and_change_nothing():
    sim = GearboxSimulator(sample_rate_hz=2000.0, backlash_enabled=False)
    sim.step(100)
    before = (sim.mesh_factors.copy(), sim.crack, sim.backlash_mm, sim.noise_rel, sim.params)
    bad_calls = [
        lambda: sim.set_stiffness_factor(-1.0),
        lambda: sim.set_stiffness_factor(float('nan')),
        lambda: sim.set_stiffness_factor(5.0),          # highest mode 559 Hz > 2000/4 Hz
        lambda: sim.set_mesh_factors([1, 1, 1]),
        lambda: sim.set_mesh_factors([1, 1, 0, 1, 1, 1]),
        lambda: sim.set_crack(mesh='sun_planet_7'),
        lambda: sim.set_crack(depth=1.2),
        lambda: sim.set_crack(growth_per_s=-1),
        lambda: sim.set_backlash(True, -0.1),
        lambda: sim.set_noise(-0.5),
        lambda: sim.set_params(GearboxParams(sun_inertia=0.0)),
        lambda: sim.set_params(GearboxParams(mesh_stiffness=500.0)),   # too stiff for 2 kHz
        lambda: sim.set_sample_rate(500.0),
        lambda: sim.step(-3),
        lambda: sim.step(5, input_torque_nm=[1.0, 2.0]),
    ]
    for call in bad_calls:
        with pytest.raises(ValueError) as info:
            call()
        assert '\n' not in str(info.value) and str(info.value)
    after = (sim.mesh_factors, sim.crack, sim.backlash_mm, sim.noise_rel, sim.params)
    np.testing.assert_array_equal(after[0], before[0])
    assert after[1:] == before[1:]
    assert sim.step(50).shape == (50, 7)


def test_sample_rate_limits():
    with pytest.raises(ValueError, match='too low'):
        GearboxSimulator(sample_rate_hz=900.0)
    GearboxSimulator(sample_rate_hz=1000.0).step(10)
    sim = GearboxSimulator(sample_rate_hz=20000.0, backlash_enabled=True)
    out = sim.step(2000)
    np.testing.assert_allclose(np.diff(out[:, 0]), 5e-5, rtol=1e-9)
    sim.set_sample_rate(10000.0)
    nxt = sim.step(10)
    assert nxt[0, 0] == pytest.approx(0.1) and nxt[1, 0] - nxt[0, 0] == pytest.approx(1e-4)


def test_sensor_noise_is_relative():
    clean = GearboxSimulator(seed=9).step(20000)
    noisy_sim = GearboxSimulator(seed=9, noise_rel=0.1)
    noisy = noisy_sim.step(20000)
    np.testing.assert_array_equal(noisy[:, :2], clean[:, :2])   # torque stream unchanged
    ratio = (noisy - clean)[:, 2:].std(axis=0) / clean[:, 2:].std(axis=0)
    np.testing.assert_allclose(ratio, 0.1, rtol=0.05)
    noisy_sim.set_noise(0.0)


def test_set_params_carries_state_and_planet_count():
    sim = GearboxSimulator(seed=1)
    sim.step(1000)
    G, _ = mesh_vectors(PAPER)
    theta, omega = sim.next_state()
    sim.set_params(PAPER.replace(carrier_inertia=3.5, sun_inertia=0.5))
    # the mesh deflections and their rates carry over exactly (only the invisible
    # rigid-body share of Θ is re-projected in the new mass metric)
    t2, w2 = sim.next_state()
    np.testing.assert_allclose(G @ t2, G @ theta, rtol=1e-9)
    np.testing.assert_allclose(G @ w2, G @ omega, rtol=1e-9)
    assert sim.step(10).shape == (10, 7)
    sim.set_params(GearboxParams(n_planets=4))
    assert sim.channel_names[-3:] == ['planet_3', 'planet_4', 'carrier']
    assert sim.step(10).shape == (10, 8)
    assert len(sim.true_modes()[1]) == 8
    angle, velocity = sim.last_sample()
    assert angle.shape == velocity.shape == (6,)


def test_speed_change_keeps_the_mesh_phase():
    sim = GearboxSimulator(input_speed_rpm=1500.0)
    sim.set_crack(mesh='sun_planet_1', depth=0.3)
    sim.step(1234)
    f_m = sim.frequencies_hz()['mesh_hz']
    assert sim.mesh_cycles_at(sim.sim_time_s) == pytest.approx(f_m * sim.sim_time_s)
    before = sim.mesh_cycles_at(sim.sim_time_s)
    sim.set_input_speed(3000.0)
    assert sim.mesh_cycles_at(sim.sim_time_s) == pytest.approx(before)
    assert sim.mesh_cycles_at(sim.sim_time_s + 0.1) == pytest.approx(before + 0.2 * f_m)
    sim.step(100)


def test_mean_rotation_follows_the_rigid_mode_and_speed_changes():
    sim = GearboxSimulator(sample_rate_hz=5000.0, input_speed_rpm=600.0, seed=2)
    w_sun = 600.0 * 2 * np.pi / 60
    v = sim.rotation_velocity_rad_s()
    assert v[0] == pytest.approx(w_sun)
    assert v[0] / v[-1] == pytest.approx(2 * 92.5 * np.cos(np.radians(24.6)) / 40.5, rel=1e-9)
    # a rotation along φ0 meets no mesh: every mesh deflection rate is zero
    G, _ = mesh_vectors(PAPER)
    np.testing.assert_allclose(G @ v, 0, atol=1e-9 * np.abs(G).max() * w_sun)
    out = sim.step(5000)
    angle, speed = sim.last_rotation()
    np.testing.assert_allclose(angle, v * out[-1, 0], rtol=1e-12)
    np.testing.assert_array_equal(speed, v)
    # the vibration columns stay vibration (microradians), the rotation is separate
    assert np.abs(out[:, 2:]).max() < 1e-3
    sim.set_input_speed(1200.0)
    before = sim.rotation_at(sim.sim_time_s)[0]
    np.testing.assert_allclose(before, v * sim.sim_time_s, rtol=1e-12)   # continuous
    sim.step(2500)
    np.testing.assert_allclose(sim.rotation_at(sim.sim_time_s)[0], before + 2 * v * 0.5,
                               rtol=1e-12)
    base = GearboxSimulator(GearboxParams(radii='base'), input_speed_rpm=600.0)
    vb = base.rotation_velocity_rad_s()
    assert vb[0] / vb[-1] == pytest.approx(2 * 92.5 / 40.5, rel=1e-9)
    base.set_params(GearboxParams(n_planets=4, radii='base'))
    base.step(10)
    assert base.last_rotation()[0].shape == (6,)


def test_rattle_scenario_uses_its_backlash():
    from condition_monitoring_sim.scenario import load_scenario
    params = dict(load_scenario('rattle').node('gearbox_sim').params, noise_rel=0.0)
    assert params['backlash_enabled']
    for seed in (params['seed'], 101, 202):
        sim = from_node_parameters(dict(params, seed=seed))
        sim.step(5000)   # 1 s: away from the static start
        stats = sim.contact_statistics(sim.step(15000)[:, 2:])
        # measured: ~0.81 in the gap, ~0.075 on the back flank, ~180 back-flank contacts/s
        assert stats['gap_fraction'] > 0.3, stats
        assert stats['back_flank_fraction'] > 0.02, stats
        assert stats['back_flank_impacts_per_s'] > 50, stats
    # the paper's load (100 N*m, default fluctuation): the meshes stay in contact
    quiet = GearboxSimulator(backlash_enabled=True, seed=1)
    quiet.step(5000)
    stats = quiet.contact_statistics(quiet.step(15000)[:, 2:])
    assert stats['gap_fraction'] < 0.05 and stats['back_flank_impacts_per_s'] == 0, stats


def test_contact_statistics_counts_back_flank_contacts():
    from gearbox_sim.faults import contact_statistics
    fs, b = 1000.0, 0.1
    t = np.arange(2000) / fs
    d = 0.15 * np.sin(2 * np.pi * 5 * t)   # 5 Hz: 5 back-flank contacts a second per mesh
    d = np.column_stack([d, -d, np.full_like(d, 0.2)])
    st = contact_statistics(d, b, fs, drive_sign=[1, -1, 1])
    assert st['back_flank_impacts_per_s'] == pytest.approx(2 * 5, rel=0.05)   # two meshes
    # |sin| < 2/3 of the time in the gap for the two swinging meshes, the third in contact
    gap = 2 * np.arcsin(b / 0.15) / np.pi
    assert st['gap_fraction'] == pytest.approx(2 / 3 * gap, abs=0.01)
    # a contact, then chatter of ±0.5 % of b about -b (21 raw crossings), then a second contact:
    # the hysteresis (a contact starts below -1.02 b, ends above -b) counts two
    chatter = np.concatenate([[0.0, -0.103], np.tile([-0.1005, -0.0995], 20), [-0.103, 0.0]])
    st = contact_statistics(chatter[:, None], b, fs, [1])
    assert st['back_flank_impacts_per_s'] * chatter.size / fs == pytest.approx(2)
