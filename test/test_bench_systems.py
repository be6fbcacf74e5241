"""The benchmark's independent systems (benchmarks/systems.py) against independent
solutions: closed forms, a finite-difference plate, openseespy's own eigen solver, and
the spectra of a few seconds of their streams."""
import copy
import os
import sys

import numpy as np
import pytest
from scipy import linalg, signal
from scipy.sparse import diags, identity, kron
from scipy.sparse.linalg import eigsh

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', 'benchmarks'))
import systems  # noqa: E402


def _opensees_or_skip():
    try:
        systems.import_opensees()
    except systems.OpenSeesUnavailable as exc:
        pytest.skip(f'openseespy not importable: {exc}')


@pytest.fixture(scope='module')
def built():
    out, skipped = systems.build_systems()
    return out, skipped


def test_at_least_ten_systems_three_held_out_and_the_ranges(built):
    out, skipped = built
    if skipped:                      # without openseespy: the scipy systems only
        assert all('openseespy' in s for s in skipped)
        assert len(out) >= 8
    else:
        assert len(out) >= 10
        assert sum(s.held_out for s in out) >= 3
    f1 = [float(np.min(s.true_hz)) for s in out]
    assert min(f1) <= 0.5 + 1e-9 and max(f1) >= 500.0 - 1e-9
    fs = [s.sample_rate_hz for s in out]
    assert min(fs) == 100.0 and max(fs) == 10000.0
    zeta = np.concatenate([s.zeta for s in out])
    assert zeta.min() >= 0.005 - 1e-9 and zeta.max() <= 0.05 + 1e-9
    assert any(s.measured for s in out) and any(not s.measured for s in out)
    assert any(s.harmonics_hz for s in out)
    if not skipped:                  # the full run's false-alarm count spans 10 h
        assert sum(s.meta['healthy_s'] for s in out) >= 10 * 3600.0
    for s in out:
        assert np.all(np.diff(s.true_hz) >= 0) and np.all(s.true_hz < 0.4 * s.sample_rate_hz)
        assert s.shapes.shape == (s.n_sensors, len(s.true_hz))
        assert s.force_shapes.shape[1] == len(s.true_hz)


def test_chain_matches_the_closed_form():
    # uniform fixed-free chain: ω_r = 2 sqrt(k/m) sin((2r - 1) π / (2 (2n + 1)))
    n, k = 6, 2.5e3
    f, _ = systems.modes_of(np.eye(n), systems.chain_stiffness(np.full(n, k)))
    r = np.arange(1, n + 1)
    exact = 2 * np.sqrt(k) * np.sin((2 * r - 1) * np.pi / (2 * (2 * n + 1))) / (2 * np.pi)
    np.testing.assert_allclose(f, exact, rtol=1e-10)
    s = systems.chain_system('c', n, 3.0, 200.0, 0.02, 0.05)
    np.testing.assert_allclose(s.true_hz, exact * 3.0 / exact[0], rtol=1e-10)
    w2 = linalg.eigvalsh(s.meta['K'], s.meta['M'])
    np.testing.assert_allclose(np.sqrt(w2) / (2 * np.pi), s.true_hz, rtol=1e-10)


def test_plate_matches_a_finite_difference_solution():
    # Navier plate vs the squared 2-D Dirichlet Laplacian on a grid (simply supported:
    # w = 0 and ∇²w = 0 on the edges, so the plate operator is the Laplacian squared)
    a, b, h, e, nu, rho = 1.0, 0.8, 0.01, 7.0e10, 0.33, 2700.0
    f, _, _ = systems.plate_modes(a, b, h, e, nu, rho, [(0.3, 0.3)])
    nx, ny = 80, 64
    lap = [diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(m, m)) / (d * d)
           for m, d in ((nx - 1, a / nx), (ny - 1, b / ny))]
    L = kron(lap[0], identity(ny - 1)) + kron(identity(nx - 1), lap[1])
    lam = np.sort(-eigsh(L.tocsc(), k=5, sigma=0, which='LM')[0])
    d = e * h ** 3 / (12 * (1 - nu ** 2))
    f_fd = lam * np.sqrt(d / (rho * h)) / (2 * np.pi)
    np.testing.assert_allclose(f_fd, f[:5], rtol=0.01)


def test_opensees_frames_and_deck_agree_with_their_extracted_matrices():
    _opensees_or_skip()
    fr = systems.opensees_frames(3, 2, mass_factors=(1.0, 1.01), link_area_m2=2.0e-7)
    f = np.sqrt(linalg.eigvalsh(fr['K'], fr['M'])) / (2 * np.pi)
    np.testing.assert_allclose(f[:len(fr['eigen_hz'])], fr['eigen_hz'], rtol=1e-6)
    # two coupled frames: their modes come in pairs under 2 % apart
    gaps = (f[1:6:2] - f[0:6:2]) / f[0:6:2]
    assert np.all((gaps > 0) & (gaps < 0.02)), gaps
    dk = systems.opensees_deck()
    fd = np.sqrt(linalg.eigvalsh(dk['K'], dk['M'])) / (2 * np.pi)
    np.testing.assert_allclose(fd[:len(dk['eigen_hz'])], dk['eigen_hz'], rtol=1e-6)
    # a continuous two-span beam's first mode is a simply supported span's (antisymmetric)
    ss = np.pi / (2 * 30.0 ** 2) * np.sqrt(3.5e10 * 0.8 / 1.2e4)
    assert abs(fd[0] - ss) / ss < 0.01


def _peaks_near(y, fs, f_hz, tol=0.03):
    """Whether the summed response PSD has a local maximum within tol of each f."""
    nper = int(2 ** np.ceil(np.log2(fs / (0.4 * tol * min(f_hz)))))
    nper = min(nper, len(y) // 2)
    f, p = signal.welch(y, fs, nperseg=nper, axis=0)
    p = p.sum(axis=1)
    peaks = f[signal.argrelmax(p, order=1)[0]]
    return [bool(len(peaks)) and np.min(np.abs(peaks - x)) <= tol * x for x in f_hz]


class _Chirp:
    """The same swept sine on every force (deterministic)."""

    def __init__(self, n_forces, f0_hz):
        self.n, self.f0 = n_forces, f0_hz

    def __call__(self, rng, t_s):
        x = np.sin(2 * np.pi * self.f0 * t_s * (0.5 + 0.1 * t_s))
        return np.repeat(x[:, None], self.n, axis=1)


def test_every_stream_is_finite_continuous_and_rings_at_its_first_mode(built):
    out, _ = built
    for s in out:
        fs = s.sample_rate_hz
        n = int(max(4.0, 200.0 / s.true_hz[0]) * fs)
        st = s.stream(3)
        whole = st.step(n)
        assert whole.shape == (n, len(s.measured) + s.n_sensors)
        assert np.all(np.isfinite(whole))
        # blocks join without a seam: under the same deterministic forces and no sensor
        # noise, two blocks give the samples of one call
        a, b = s.stream(4), s.stream(4)
        for x in (a, b):
            x.noise_std[:] = 0.0
            x.excitation = _Chirp(s.force_shapes.shape[0], s.true_hz[0])
        one = a.step(n)
        two = np.vstack([b.step(n // 3), b.step(n - n // 3)])
        np.testing.assert_allclose(two, one, rtol=1e-9, atol=1e-12 * np.abs(one).max())
        assert _peaks_near(whole[:, len(s.measured):], fs, s.true_hz[:1], 0.05)[0], s.name


def test_stiffness_loss_moves_the_response_peaks():
    s = systems.chain_system('c', 3, 10.0, 200.0, 0.01, 0.01)
    st = s.stream(5)
    st.step(2000)
    after = copy.deepcopy(st)
    after.set_stiffness_factor(0.81)                  # frequencies x 0.9
    np.testing.assert_allclose(after.true_hz(), 0.9 * s.true_hz, rtol=1e-12)
    y = after.step(int(120 * 200.0))
    assert all(_peaks_near(y, 200.0, 0.9 * s.true_hz, tol=0.015))
    # the strongest line around the old fundamental is the new one
    f, p = signal.welch(y, 200.0, nperseg=4096, axis=0)
    near = (f > 0.8 * s.true_hz[0]) & (f < 1.1 * s.true_hz[0])
    top = f[near][np.argmax(p.sum(axis=1)[near])]
    assert abs(top - 0.9 * s.true_hz[0]) < 0.015 * 0.9 * s.true_hz[0]


def test_level_cycle_and_moving_loads_are_non_stationary():
    exc = systems.RandomForces(1, level_decades=1.0, level_period_s=600.0)
    lv = exc.level(np.array([0.0, 300.0, 600.0]))
    np.testing.assert_allclose(lv, [1.0, 10.0, 1.0], rtol=1e-12)
    loads = systems.MovingLoads(np.arange(11) * 6.0, mean_gap_s=3.0, fs=100.0)
    rng = np.random.default_rng(0)
    f = np.vstack([loads(rng, np.arange(k * 100, (k + 1) * 100) / 100.0) for k in range(60)])
    total = -f.sum(axis=1)
    # vehicles come and go: the deck's total load varies far beyond the ambient forces
    assert total.max() > 10 * 2.0e3 * np.sqrt(11) and total.min() < total.max() / 5
