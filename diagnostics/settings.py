"""The one rule that configures the modal analysis from the stream (no ROS import).

``derive_settings`` gives the monitor's segment, band, hop, windows and model orders
from the sample rate and the analysis window; the monitor (diagnostics.monitor) fills
the settings its configuration leaves unset with it, and the survey
(diagnostics.survey) asks it what window would track a mode.
"""
from collections.abc import Mapping
from typing import Any

import numpy as np

MAX_BAND_BINS = 4096       # spectral lines up to the band's top (bounds memory and time)
MAX_HANKEL_ROWS = 180      # block rows x channels of the SSI Hankel matrix (eigh cost)
MAX_BLOCK_ROWS = 24        # more lags fit noise poles that pass the stability checks


def derive_settings(sample_rate_hz: float, window_s: float, n_responses: int,
                    method: str = 'ssi', overlap: float = 0.5,
                    given: Mapping[str, Any] | None = None
                    ) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The one rule that configures the analysis from the stream.

    With fs the measured sample rate and W the analysis window (s):

    * top of the band  f_hi = 0.4·fs (below Nyquist with room for the anti-alias roll-off);
    * Welch segment    nperseg = the power of two nearest fs·W/8 (at 50 % overlap about 15
      averages per window), at most the power of two with ≤ MAX_BAND_BINS lines below f_hi,
      at least 64;
    * bottom of the band f_lo = the larger of 3 spectral lines (3·fs/nperseg: a peak needs
      lines on both sides) and 10 cycles per window (10/W): below it a mode cannot be
      identified from this window;
    * SSI block rows   i = ⌈fs / (4·f_lo)⌉ lags (the correlations span a quarter period of
      the lowest mode), limited to i ≤ MAX_BLOCK_ROWS, i·channels ≤ MAX_HANKEL_ROWS,
      i ≥ 8 and 2i < nperseg/2. SSI runs in sub-bands, each on correlations decimated to
      just above it (modal_id.ssi_bands): a low sub-band's lag step is D/fs, so its block
      rows span D times longer and reach f_lo, and the rows are cut there to keep the
      lags within half a correlation segment;
    * hop = W/10, short window = W/4 (at least one segment each);
    * baseline windows = max(5, ⌈W/(2·hop)⌉ + 1): the baseline spans at least 1.5 windows
      of data, so its scatter is not only that of a few almost identical windows;
    * model orders: SSI up to min((i−1)·channels, max(40, 4·channels)), LSCF up to 20.

    ``given`` (name → value, None = derive) overrides any of them. Returns
    (settings dict, tuple of the names that were derived). Streams from 50 Hz to 20 kHz
    and modes from f_lo to 0.4·fs are covered by the same rule.
    """
    fs, W = float(sample_rate_hz), float(window_s)
    if not (fs > 0 and W > 0):
        raise ValueError('sample rate and window must be positive')
    given = {k: v for k, v in (given or {}).items() if v is not None}
    derived: list[str] = []

    def pick(name: str, value: Any) -> Any:
        if name in given:
            return given[name]
        derived.append(name)
        return value
    band = given.get('band_hz')
    f_hi = 0.4 * fs if band is None else float(band[1])
    cap = 2 ** int(np.floor(np.log2(max(64.0, MAX_BAND_BINS * fs / max(f_hi, 1e-9)))))
    near = 2 ** int(round(np.log2(max(fs * W / 8.0, 1.0))))
    nperseg = int(pick('nperseg', int(min(max(64, near), cap))))
    l = max(1, int(n_responses))
    i_max = max(8, min(MAX_BLOCK_ROWS, MAX_HANKEL_ROWS // l, nperseg // 4 - 1))
    f_lo_spec = max(3.0 * fs / nperseg, 10.0 / W)
    rows = int(pick('ssi_block_rows',
                    int(min(i_max, max(8, np.ceil(fs / (4.0 * f_lo_spec)))))))
    f_lo = f_lo_spec
    band = pick('band_hz', (f_lo, f_hi))
    step_s = nperseg * (1.0 - overlap) / fs
    hop = pick('hop_s', max(W / 10.0, step_s))
    fast = pick('fast_window_s', max(W / 4.0, nperseg / fs))
    ssi_order = pick('ssi_max_order', int(min((rows - 1) * l, max(40, 4 * l))))
    lscf_order = pick('lscf_max_order', 20)
    step_hops = max(1, int(round(hop / step_s)))    # the monitor rounds the hop to segments
    n_base = pick('baseline_windows', int(max(5, np.ceil(W / (2.0 * step_hops * step_s)) + 1)))
    return (dict(baseline_windows=int(n_base), nperseg=nperseg, band_hz=(float(band[0]), float(band[1])), hop_s=float(hop),
                 fast_window_s=float(fast), ssi_block_rows=rows, ssi_max_order=int(ssi_order),
                 lscf_max_order=int(lscf_order)), tuple(derived))
