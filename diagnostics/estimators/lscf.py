"""LSCF on measured FRFs (modal_id.identify_frf), the method with a measured input."""
from collections.abc import Sequence

from diagnostics.estimators.base import Band, EstimatorSettings, InputChannels, ModalEstimator
from diagnostics.frf import CrossSpectra
from diagnostics.modal_id import Mode, identify_frf

# A sub-band of the long window's LSCF fit that held no mode in EMPTY_BAND_FITS fits in a
# row is fitted again only every EMPTY_BAND_REFIT_HOPS fits (at 5 kHz the gearbox's band to
# 0.4 fs splits into seven sub-bands, six of them empty). Shifts are judged on the modes
# that are tracked, whose sub-bands are fitted every hop; a mode appearing in an empty
# sub-band is seen at most this many hops late (new modes far from the baseline raise
# nothing). Tried: a refit every 8 fits left a 100 Hz chain without a baseline in 120 s;
# one empty fit instead of three lost a crack's shifted mode for 8 fits after the restart
# (test_diagnostics_node).
EMPTY_BAND_REFIT_HOPS = 4
EMPTY_BAND_FITS = 3


class LscfEstimator(ModalEstimator):
    """Common-denominator LSCF on the H1 FRFs input(s) → responses, in sub-bands.

    The long window's fits remember which sub-bands held no mode (``restart`` forgets).
    """

    name = 'frf'
    needs_input = True
    band_lines_only = True

    def __init__(self, settings: EstimatorSettings, inp: InputChannels) -> None:
        super().__init__(settings, inp)
        self._empty_bands: dict[Band, tuple[int, int]] = {}   # core -> (empty fits in a
        #                                                      row, hops since a fit)

    def restart(self) -> None:
        """Forget which sub-bands held no mode."""
        self._empty_bands = {}

    def short_band(self, band_hz: Band, tracked_hz: Sequence[float], gate: float) -> Band:
        """Return the part of ``band_hz`` around the tracked modes (within 1.5 gates of them).

        The short window only serves to compare with them.
        """
        if not tracked_hz:
            return band_hz
        return (max(band_hz[0], min(tracked_hz) * (1 - 1.5 * gate)),
                min(band_hz[1], max(tracked_hz) * (1 + 1.5 * gate)))

    def fit(self, spectra: CrossSpectra, outs: list[int], band_hz: Band, long_window: bool,
            kept_hz: Sequence[float]) -> list[Mode]:
        """Identify the modes of one window by LSCF on the FRFs (see ModalEstimator.fit)."""
        order = self.settings.lscf_max_order
        assert self.inp is not None   # needs_input: refused on an output-only stream
        if not long_window:
            return identify_frf(spectra, self.inp, outs, band_hz, max_order=order)[0]
        # empty sub-bands of the long window: refitted every EMPTY_BAND_REFIT_HOPS fits
        # once they were empty in EMPTY_BAND_FITS fits in a row (a mode found now and then
        # keeps its sub-band fitted every hop), while learning too: a fleet starts
        # together, and its learning fits came in a burst. A sub-band holding a baseline
        # mode is fitted at every hop, found or not: a tracked mode missed in a few noisy
        # windows must be looked for again at once
        skip = {k for k, (empty, since) in self._empty_bands.items()
                if empty >= EMPTY_BAND_FITS and since < EMPTY_BAND_REFIT_HOPS
                and not any(k[0] <= f <= k[1] for f in kept_hz)}
        counts: dict[Band, int] = {}
        modes = identify_frf(spectra, self.inp, outs, band_hz, max_order=order, skip=skip,
                             band_counts=counts)[0]
        for k in skip:
            empty, since = self._empty_bands[k]
            self._empty_bands[k] = (empty, since + 1)
        for k, n in counts.items():
            if n:
                self._empty_bands.pop(k, None)
            else:
                self._empty_bands[k] = (self._empty_bands.get(k, (0, 0))[0] + 1, 1)
        return modes
