"""The interface every modal identification method of the monitor implements.

A method turns one window of cross-spectra (diagnostics.frf.CrossSpectra) into modes
(diagnostics.modal_id.Mode). The monitor (diagnostics.monitor.ModalMonitor) asks it how
to cut the stream into segments (``layout``), which part of the band the short window
needs (``short_band``), and for the modes of a window (``fit``); it tells it when the
data restarted (``restart``). Nothing else in the monitor depends on the method.
"""
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Protocol, Union

from diagnostics.frf import CrossSpectra
from diagnostics.modal_id import Mode

# the measured input(s): one channel index, several (multi-input FRFs), or None (output-only)
InputChannels = Union[int, list[int], None]
Band = tuple[float, float]


class EstimatorSettings(Protocol):
    """The monitor's settings a method reads.

    They are diagnostics.monitor.MonitorConfig's once its derived settings are filled in.
    A method needing a new setting adds it here and to MonitorConfig.
    """

    @property
    def sample_rate_hz(self) -> float:
        """The stream's sample rate (Hz)."""

    @property
    def nperseg(self) -> int:
        """Samples per Welch segment."""

    @property
    def overlap(self) -> float:
        """Fraction of a segment shared with the next."""

    @property
    def band_hz(self) -> Band:
        """(low, high) band fitted (Hz)."""

    @property
    def lscf_max_order(self) -> int:
        """Highest LSCF model order."""

    @property
    def ssi_max_order(self) -> int:
        """Highest SSI model order."""

    @property
    def ssi_block_rows(self) -> int:
        """SSI block rows (lags) of the Hankel matrix."""


@dataclass(frozen=True)
class SpectraLayout:
    """How the monitor's CrossSpectrumAccumulator cuts the stream for a method.

    Attributes
    ----------
    segment : int
        Samples per segment.
    overlap : float
        Fraction of a segment shared with the next, in [0, 1).
    window : str
        Data window of a segment (a scipy.signal.get_window name).
    nfft : int
        FFT length (samples), >= ``segment``.
    max_frequency_hz : float
        Highest spectral line kept (Hz).
    """

    segment: int
    overlap: float
    window: str
    nfft: int
    max_frequency_hz: float


class ModalEstimator(ABC):
    """One identification method; subclasses set ``name`` and implement ``fit``.

    Parameters
    ----------
    settings : EstimatorSettings
        The monitor's resolved settings.
    inp : int, list of int or None
        Column(s) of the measured input(s) in the spectra; None for an output-only method.

    Attributes
    ----------
    name : str
        The name the ``method`` setting selects it by (registry.register).
    needs_input : bool
        The method needs a measured input (it fits FRFs): refused on an output-only
        stream, and blind while the input channel is faulty.
    band_lines_only : bool
        Its spectra are needed on the lines of the fitted band only (FRFs), not on all
        lines up to the stored top (correlations).
    """

    name: ClassVar[str]
    needs_input: ClassVar[bool] = False
    band_lines_only: ClassVar[bool] = False

    def __init__(self, settings: EstimatorSettings, inp: InputChannels) -> None:
        self.settings = settings
        self.inp = inp

    def layout(self) -> SpectraLayout:
        """Return the segments for this method.

        By default Welch's: Hann-windowed ``nperseg`` samples at the configured overlap,
        lines up to the band's top.
        """
        s = self.settings
        return SpectraLayout(s.nperseg, s.overlap, 'hann', s.nperseg, s.band_hz[1])

    def short_band(self, band_hz: Band, tracked_hz: Sequence[float], gate: float) -> Band:
        """Return the band (Hz) the short window is fitted on.

        Given the tracked modes' frequencies ``tracked_hz`` (Hz) and the tracker's relative
        ``gate``; by default the whole ``band_hz``.
        """
        return band_hz

    def restart(self) -> None:
        """Forget what was learnt about earlier windows: the data restarted.

        A change, a new baseline or a new stream restarts it. Nothing to forget by default.
        """

    @abstractmethod
    def fit(self, spectra: CrossSpectra, outs: list[int], band_hz: Band, long_window: bool,
            kept_hz: Sequence[float]) -> list[Mode]:
        """Identify the modes of one window.

        Parameters
        ----------
        spectra : CrossSpectra
            The window's averaged cross-spectra (all channels).
        outs : list of int
            The response columns to identify from (the healthy ones).
        band_hz : (float, float)
            The band to fit (Hz).
        long_window : bool
            True for the long window (fitted every few hops, its state may be kept
            between fits), False for the short one.
        kept_hz : sequence of float
            Baseline frequencies (Hz) of the tracked modes: parts of the band holding
            one must be looked at in every fit.

        Returns
        -------
        list of Mode
            Sorted by frequency, shapes over ``outs``.
        """
