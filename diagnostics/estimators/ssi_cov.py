"""Covariance-driven SSI on output correlations (modal_id.identify_ssi): output-only."""
from collections.abc import Sequence

from diagnostics.estimators.base import Band, ModalEstimator, SpectraLayout
from diagnostics.frf import CrossSpectra
from diagnostics.modal_id import Mode, choose_decimation, identify_ssi


class SsiCovEstimator(ModalEstimator):
    """SSI-cov in sub-bands on decimated correlations of the responses."""

    name = 'ssi'

    def layout(self) -> SpectraLayout:
        """Return boxcar segments of nperseg/2, zero-padded to nperseg, no overlap.

        Every lag product of the data counts once (lower variance than Hann-windowed Welch
        spectra, nothing to untaper); lines kept up to the top sub-band's decimated
        Nyquist frequency and two lines beyond.
        """
        s = self.settings
        fs, nfft = s.sample_rate_hz, s.nperseg
        d = choose_decimation(nfft, fs, s.band_hz[1])
        return SpectraLayout(nfft // 2, 0.0, 'boxcar', nfft, fs / (2 * d) + 2 * fs / nfft)

    def fit(self, spectra: CrossSpectra, outs: list[int], band_hz: Band, long_window: bool,
            kept_hz: Sequence[float]) -> list[Mode]:
        """Identify the modes of one window by SSI-cov (see ModalEstimator.fit)."""
        s = self.settings
        return identify_ssi(spectra, outs, band_hz, block_rows=s.ssi_block_rows,
                            max_order=s.ssi_max_order)[0]
