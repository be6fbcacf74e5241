"""Modal data exchange as Universal File Format (UFF/UNV) files, through pyuff.

Plain Python + numpy, no ROS. Out of ``cm_sim analyze --uff OUT.uff``:

* dataset 58, one per response and measured input: the H1 FRF of the last analysed
  window over its band (function type 4, complex, frequency abscissa in Hz); output-only,
  each response's auto power spectral density instead (function type 9, real);
* dataset 55, one per mode the last window identified: normal mode (analysis type 2),
  frequency (Hz), viscous damping ratio, the real shape (rotated so its largest entry is
  real) with one value per channel, as the first direction of that channel's node.

Channels are nodes numbered 1.. in the monitor's order (inputs, then responses); their
names are in the ID lines. In: dataset-58 time histories (function type 1, time abscissa
in s), one per channel on one common time grid, named by their first ID line (else
``node<N>:<dir>``), read as a sample table for ``cm_sim analyze``.
"""
import os
from typing import Optional

import numpy as np

from cm_base.errors import MissingDependency

UFF_SUFFIXES = ('.uff', '.unv')
FUNC_TIME, FUNC_FRF, FUNC_PSD = 1, 4, 9   # dataset 58 function types
ABSCISSA_TIME, ABSCISSA_FREQ = 17, 18     # dataset 58 specific data types
SPEC_UNKNOWN = 0                          # the channels' physical quantity is not known


class UffError(ValueError):
    """A UFF file cannot be read as a sample table (one line)."""


def _pyuff():
    try:
        import pyuff
    except ImportError:
        raise MissingDependency("UFF files need pyuff: pip install pyuff (the extra "
                                "'uff')") from None
    return pyuff


def is_uff(path: str) -> bool:
    """True for a ``.uff`` / ``.unv`` file name."""
    return path.lower().endswith(UFF_SUFFIXES)


def real_shape(shape: np.ndarray) -> np.ndarray:
    """A complex mode shape rotated so its largest entry is real and positive, real part
    kept (a normal mode's shape; the imaginary rest is the mode's complexity)."""
    s = np.asarray(shape, dtype=complex)
    if not s.size or not np.any(s):
        return np.zeros(s.shape)
    k = int(np.argmax(np.abs(s)))
    return np.real(s * np.exp(-1j * np.angle(s[k])))


def spectra_datasets(spectra, names: list, n_inputs: int, band_hz: tuple) -> list:
    """Dataset-58 dicts of one window's CrossSpectra (channels ``names``, the first
    ``n_inputs`` measured inputs) over ``band_hz`` (Hz): H1 FRFs, or auto PSDs when
    output-only."""
    pyuff = _pyuff()
    f = np.asarray(spectra.freqs_hz, dtype=float)
    bins = np.flatnonzero((f >= band_hz[0]) & (f <= band_hz[1]))
    if len(bins) < 2:
        return []
    sl = slice(int(bins[0]), int(bins[-1]) + 1)
    x = f[sl]
    outs = list(range(n_inputs, len(names)))
    common = dict(binary=0, abscissa_spacing=1, abscissa_spec_data_type=ABSCISSA_FREQ,
                  ordinate_spec_data_type=SPEC_UNKNOWN, orddenom_spec_data_type=SPEC_UNKNOWN,
                  abscissa_axis_units_lab='Hz', x=x)
    out = []
    if n_inputs:
        H, _ = spectra.frf(list(range(n_inputs)), outs, sl)
        for j, o in enumerate(outs):
            for i in range(n_inputs):
                out.append(pyuff.prepare_58(
                    func_type=FUNC_FRF, id1=f'H1 {names[o]} / {names[i]}', id2=names[o],
                    id3=names[i], id4='cm_sim analyze: last window', rsp_node=o + 1,
                    rsp_dir=1, ref_node=i + 1, ref_dir=1, rsp_ent_name=names[o][:10],
                    ref_ent_name=names[i][:10], data=H[:, j, i].astype(complex), **common))
        return out
    psd = np.real(spectra.auto(outs, sl))
    for j, o in enumerate(outs):
        out.append(pyuff.prepare_58(
            func_type=FUNC_PSD, id1=f'PSD {names[o]}', id2=names[o], id3=names[o],
            id4='cm_sim analyze: last window (output-only)', rsp_node=o + 1, rsp_dir=1,
            ref_node=o + 1, ref_dir=1, rsp_ent_name=names[o][:10],
            ref_ent_name=names[o][:10], data=psd[:, j].astype(float), **common))
    return out


def mode_datasets(modes: list, names: list, n_inputs: int) -> list:
    """Dataset-55 dicts, one per mode: ``modes`` are (mode number, frequency Hz, damping
    ratio, complex shape over the response channels or None)."""
    pyuff = _pyuff()
    n_resp = len(names) - n_inputs
    nodes = np.arange(n_inputs + 1, len(names) + 1)
    out = []
    for number, freq_hz, damping, shape in modes:
        r1 = np.zeros(n_resp)
        if shape is not None and len(shape) == n_resp:
            r1 = real_shape(shape)
        out.append(pyuff.prepare_55(
            id1=f'mode {number}: {freq_hz:.6g} Hz, damping {100 * damping:.4g} %',
            id2='channels: ' + ','.join(names[n_inputs:]), id3='cm_sim analyze: last window',
            id4='NONE', id5='NONE', model_type=1, analysis_type=2, data_ch=2,
            spec_data_type=SPEC_UNKNOWN, data_type=2, n_data_per_node=3, r1=r1,
            r2=np.zeros(n_resp), r3=np.zeros(n_resp), load_case=1, mode_n=int(number),
            freq=float(freq_hz), modal_m=0.0, modal_damp_vis=float(damping),
            modal_damp_his=0.0, node_nums=nodes))
    return out


def write_uff(path: str, datasets: list) -> None:
    """Write dataset dicts to the UFF file ``path`` (ASCII): to a temporary file beside
    it, renamed onto ``path`` once complete, so a failure leaves no half-written file."""
    pyuff = _pyuff()
    tmp = f'{path}.partial-{os.getpid()}.uff'
    try:
        pyuff.UFF(tmp).write_sets(datasets, mode='overwrite')
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_time_histories(path: str, time_channel: str = 'time') -> tuple:
    """(array (n, 1 + channels), [time_channel] + channel names) of the dataset-58 time
    histories of a UFF file; UffError for a file without them or whose histories do not
    share one time grid."""
    pyuff = _pyuff()
    try:
        uff = pyuff.UFF(path)
        types = list(uff.get_set_types())
        wanted = [k for k, t in enumerate(types) if int(t) == 58]
        sets = [uff.read_sets(k) for k in wanted]
    except (OSError, ValueError, IndexError, KeyError, TypeError) as exc:
        raise UffError(f'not a readable UFF file ({type(exc).__name__}: '
                       f'{" ".join(str(exc).split())[:160]})') from None
    histories = [s for s in sets if int(s.get('func_type', -1)) == FUNC_TIME]
    if not histories:
        found = sorted({int(t) for t in types}) if types else []
        raise UffError(f'no dataset-58 time histories (function type 1) in the file '
                       f'(datasets: {", ".join(map(str, found)) or "none"})')
    x0 = np.asarray(histories[0]['x'], dtype=float)
    columns, names = [], []
    for s in histories:
        x = np.asarray(s['x'], dtype=float)
        tol_s = 1e-9 * max(1.0, abs(x0[-1]))
        if x.shape != x0.shape or not np.allclose(x, x0, rtol=0, atol=tol_s):
            raise UffError(f'time history {_name(s)!r} is on another time grid than '
                           f'{_name(histories[0])!r}: one table needs one grid')
        data = np.asarray(s['data'])
        if np.iscomplexobj(data):
            raise UffError(f'time history {_name(s)!r} is complex: not a time signal')
        columns.append(data.astype(float))
        names.append(_name(s))
    names = _unique(names, histories)
    if time_channel in names:
        raise UffError(f'a channel is named {time_channel!r}, the time column '
                       f'(--time-channel)')
    return np.column_stack([x0] + columns), [time_channel] + names


def _name(s: dict) -> str:
    label = str(s.get('id1', '')).strip()
    return label if label and label != 'NONE' else _node_name(s)


def _node_name(s: dict) -> str:
    return f"node{int(s.get('rsp_node', 0))}:{int(s.get('rsp_dir', 0))}"


def _unique(names: list, sets: list) -> list:
    """The ID-line names, or node:direction for all when two ID lines are the same."""
    if len(set(names)) == len(names):
        return names
    nodes = [_node_name(s) for s in sets]
    if len(set(nodes)) != len(nodes):
        raise UffError('two time histories have the same name and the same node and '
                       'direction: the channels cannot be told apart')
    return nodes


def last_window_modes(result) -> list:
    """(mode number, frequency Hz, damping ratio, shape or None) of the modes a
    WindowResult's report tracked in that window (the ``modes`` of its --json line)."""
    out = []
    for t in result.report.modes:
        if not np.isfinite(t.freq_hz):
            continue
        shape: Optional[np.ndarray] = None
        if t.subspace is not None and np.ndim(t.subspace) == 2:
            shape = np.asarray(t.subspace)[:, 0]
        out.append((t.index + 1, float(t.freq_hz), float(t.damping_ratio), shape))
    return out
