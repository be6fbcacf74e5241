"""diagnostics: modal tracking and crack detection on a vibration stream.

Subscribes (relative names: namespace and remap them freely)
  gearbox/vibration   std_msgs/Float64MultiArray   labelled sample blocks (input_type=vibration)
  joint_states        sensor_msgs/JointState       one sample per message (input_type=joint_state)

Publishes
  /diagnostics            diagnostic_msgs/DiagnosticArray   status '<node name>: modal tracking', ~1 Hz
  gearbox/modal_estimate  std_msgs/Float64MultiArray        tracked modes (rows 'modes')
  gearbox/frf             std_msgs/Float64MultiArray        H1 magnitude, phase, coherence (rows 'bins')

Service
  ~/reset_baseline        std_srvs/Trigger                  forget the baseline, learn it again
                                                            (refused with lock_detection: set
                                                            reset_baseline with unlock_token)

Parameters: listed below (--help), with defaults and ranges.

Levels: OK / WARN (a shift beyond warn_shift_percent, a new mode, learning that cannot
progress: every window failing, settings the stream's rate rules out: a band above
Nyquist, or a named channel the blocks lack; a faulty sensor, named by the 'sensor
health' task and left out of the identification: diagnostics.sensor_health) / ERROR (beyond error_shift_percent) /
STALE (no input for stale_timeout_s of wall time; and the last status at deactivate).
Bad input (wrong layout, missing channel, NaN, non-monotonic time, empty block, a block
above max_block_values, a duplicated or overlapping block, a block at another sample rate;
for JointState each bad sample alone) is counted, reported in the status and skipped
(diagnostics.stream decides what continues the stream); a NaN in some channels of a block
or a JointState sample is counted too but kept, a gap of those channels only (the
monitor bridges it and sensor health counts it as missing); samples whose spectra overflow
are skipped as a gap. A restarted source or a lasting rate change keeps the baseline
and the level. Analysis runs on the process's analysis worker
(cm_base.workers: one thread shared by every node a node_host holds), so
the subscription callback only parses and queues.
"""
import collections
import threading
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from cm_base.messages import (LayoutError, msg_to_table,
                              table_to_msg, time_to_seconds)
from cm_base.node_utils import (BadInputCounter, ManagedNode, NodeParameters,
                                Updater, default_hardware_id, run_node)
from cm_base.status import (MODAL_TRACKING, BadInputTask, FunctionTask,
                            InputRateTask, Level)
from cm_base.workers import analysis_worker
from diagnostics.detector import NAMES
from diagnostics.monitor import ModalMonitor, MonitorConfig, nyquist_reasons
from diagnostics.node_params import TABLE, band_of, monitor_config
from diagnostics.survey import coverage_words
from diagnostics.stream import (RATE_TOLERANCE, AnalysisQueue, GapTracker, SampleBatcher,
                                StreamConditioner)

DROP_WARN_HOLD_S = 10.0   # WARN this long (wall) after the analysis queue dropped a block
CPU_SPAN_S = 10.0      # analysis_cpu_ms_per_s: over the blocks of this much recent stream
BAD_INPUT_REASONS = ('layout', 'missing_channel', 'non_finite', 'non_monotonic_time',
                     'empty_block', 'duplicate_block', 'rate_mismatch', 'block_too_large',
                     'numeric_overflow')


BLAS_UNLIMITED = ('threadpoolctl is not installed: one BLAS thread per process is not '
                  'enforced (pip install threadpoolctl)')
_blas_unlimited_said = False


def one_blas_thread(logger):
    """A threadpoolctl limit of one BLAS thread for this process (restore it on release),
    or None without threadpoolctl: optional, it has no rosdep key. Logged once a process."""
    global _blas_unlimited_said
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        if not _blas_unlimited_said:
            _blas_unlimited_said = True
            logger.warning(BLAS_UNLIMITED)
        return None
    return threadpool_limits(limits=1, user_api='blas')


class DiagnosticsNode(ManagedNode):
    """configure: subscriptions, publishers, a lane on the analysis worker (state starts afresh);
    activate: input accepted and statuses published; deactivate: a last STALE status 'node
    deactivated', then input ignored, nothing published (the baseline is kept); cleanup:
    all released, the baseline forgotten."""

    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy Node options (parameter_overrides, cli_args, ...), e.g. from node_host
        super().__init__('diagnostics', **node_kwargs)
        self.params = NodeParameters(self, TABLE, apply=self._apply_change,
                                     configured=self.is_configured,
                                     commands={'reset_baseline': self._reset})
        self.lock = threading.Lock()
        self.monitor = None

    # -- lifecycle ----------------------------------------------------------------------
    def configure_node(self, p):
        # Small matrices only: BLAS threads cost far more than they give on a shared machine
        # (measured 8x slower per window under load): one BLAS thread in this process
        self._blas_limit = one_blas_thread(self.get_logger())
        self.bad = BadInputCounter(self.get_logger())
        self.monitor = None
        self.monitor_rate_hz = None
        self.last_result = None
        self.blocks_received = 0
        self.stream = StreamConditioner()   # restarts, rate changes (callback thread)
        self.gap_tracker = GapTracker()     # gaps in what the analysis gets (its thread)
        self._last_drop_wall = None      # wall time of the last block the queue dropped
        self._js = SampleBatcher(50)
        self._js_missing = None          # per channel NaN/inf samples dropped since a block
        self._auto_resp = None           # response channels fixed by the first good block
        self._resp = None                # response channels of the current monitor
        self._reset_after_t = None       # pending ~/reset_baseline: applies after this time
        self._failing = None             # (errors in a row, last reason) of the analysis
        self._rate_checked = None        # stream rate (Hz) the settings were checked against
        self.setting_conflicts = 0       # rates at which the settings were found impossible
        self._conflict = ''              # why, at the current rate ('' = none)
        self._missing = ''               # the last block lacked a named channel: which
        self._window_choice_said = ''    # the automatic window choice, once logged
        self._cpu_recent = collections.deque()   # (stream s, CPU s) of the recent blocks
        self._cpu_span_s = 0.0                   # their stream seconds
        self.queue = AnalysisQueue(p['queue_mb'] * 1e6)
        # deep reader queues: a busy machine delays the executor, not the publisher
        if p['input_type'] == 'vibration':
            self.own(self.create_subscription(Float64MultiArray, 'gearbox/vibration',
                                              self._on_block, 1000))
        else:
            self.own(self.create_subscription(JointState, 'joint_states', self._on_joint_state,
                                              1000))
        self.pub_modes = self.own(self.create_lifecycle_publisher(
            Float64MultiArray, 'gearbox/modal_estimate', 10))
        self.pub_frf = self.own(self.create_lifecycle_publisher(Float64MultiArray, 'gearbox/frf',
                                                                10))
        self.own(self.create_service(Trigger, '~/reset_baseline', self._on_reset))
        # the status: modal tracking, input rate and staleness, bad input (in that order)
        self.input_rate = InputRateTask(lambda: self.p['stale_timeout_s'])
        self.updater = Updater(self, MODAL_TRACKING,
                               lambda: self.p['hardware_id'] or default_hardware_id(self))
        self.updater.add(FunctionTask('modal tracking', self._modal_task))
        self.updater.add(FunctionTask('sensor health', self._sensor_task))
        self.updater.add(FunctionTask('analysis load', self._load_task))
        self.updater.add(self.input_rate)
        self.updater.add(BadInputTask(self.bad, always=BAD_INPUT_REASONS))
        self.updater.start(p['publish_period_s'])   # wall clock: STALE shows when /clock stops
        worker = self.resources.analysis_worker or analysis_worker()   # node_host lends one
        self._lane = worker.lane(self._run_job, p['queue_blocks'])
        self.get_logger().info(f'{self.updater.name}: configured for '
                               f'{"gearbox/vibration" if p["input_type"] == "vibration" else "joint_states"}')

    def release_node(self):
        limit = getattr(self, '_blas_limit', None)
        if limit is not None:
            limit.restore_original_limits()
            self._blas_limit = None
        lane = getattr(self, '_lane', None)
        if lane is not None:
            lane.close()         # waits for a window being analysed; the queue is dropped
        with self.lock:
            self.monitor = None

    # -- parameters ---------------------------------------------------------------------
    @property
    def p(self):
        return self.params.values

    def _apply_change(self, names, v):
        """Post-set: the live thresholds go to the running detector."""
        with self.lock:
            if self.monitor is not None:
                from diagnostics.detector import ERROR, WARN
                self.monitor.detector.thresholds = {WARN: float(v['warn_shift_percent']),
                                                    ERROR: float(v['error_shift_percent'])}

    def _config(self, sample_rate_hz: float) -> MonitorConfig:
        return monitor_config(self.p, sample_rate_hz)

    # -- input (subscription thread: parse, check, queue) ---------------------------------
    def _inputs(self):
        """The measured inputs: input_channel (or input_joint), comma-separated for several."""
        text = self.p['input_joint' if self.p['input_type'] == 'joint_state' else 'input_channel']
        return [c.strip() for c in text.split(',') if c.strip()]

    def _columns(self, names):
        """(time, inputs, responses) column names. Unless the responses are given by
        parameter, the first accepted block fixes them: a later block lacking one is bad."""
        tc, ins = self.p['time_channel'], self._inputs()
        resp = list(self.p['response_channels'] or self._auto_resp or
                    [c for c in names if c != tc and c not in ins])
        return tc, ins, resp

    def _on_block(self, msg):
        if not self.active:    # inactive: input ignored (lifecycle pause)
            return
        if len(msg.data) > self.p['max_block_values']:   # before any copy of it is made
            self.bad.report('block_too_large', f'{len(msg.data)} values, more than '
                                               f'max_block_values {self.p["max_block_values"]}')
            return
        try:
            cols = [d.label for d in msg.layout.dim][1:2]
            names = [c.strip() for c in cols[0].split(',')] if cols else []
            tc, ins, resp = self._columns(names)
            table, names = msg_to_table(msg, require=[tc] + ins + resp)
        except LayoutError as exc:
            text = str(exc)
            if text.startswith('missing'):
                self._missing_channels([c for c in [tc] + ins + resp if c not in names], names)
                return
            self.bad.report('empty_block' if text.startswith('empty') else 'layout', text)
            return
        if not resp:
            self._missing_channels([], names)
            return
        self._missing = ''
        idx = [names.index(c) for c in ins + resp]
        # copies: a column view would keep the whole message buffer alive in the queue,
        # beyond the bytes queue_mb counts (table[:, idx] already copies)
        if self._accept(table[:, names.index(tc)].copy(), table[:, idx], resp):
            self._auto_resp = resp

    def _on_joint_state(self, msg):
        if not self.active:
            return
        p = self.p
        names = list(msg.name)
        ins = self._inputs()
        want = list(p['joint_names']) + ins
        missing = [j for j in want if j not in names]
        if missing:
            self._missing_channels(missing, names)
            return
        self._missing = ''
        try:
            resp = np.asarray(getattr(msg, p['joint_field']), float)
            row = [resp[names.index(j)] for j in p['joint_names']]
            if ins:
                inp = np.asarray(getattr(msg, p['input_field']), float)
                row = [inp[names.index(j)] for j in ins] + row
        except IndexError:
            self.bad.report('layout', f'{p["joint_field"]}/{p["input_field"]} shorter than name')
            return
        stamp = time_to_seconds(msg.header.stamp)
        reason, detail, block = self._js.add(stamp, row)
        if reason:            # this sample alone is dropped (or kept with its NaN values)
            self.bad.report(reason, detail)
            bad = ~np.isfinite(np.asarray(row, float))
            if reason == 'non_finite' and np.isfinite(stamp) and bad.all():
                # dropped whole: told to sensor health (a sample kept with some NaN
                # values is counted by the monitor itself)
                self._js_missing = bad if self._js_missing is None else self._js_missing + bad
        if block is not None:
            missing, self._js_missing = self._js_missing, None
            self._accept(*block, list(p['joint_names']), missing)

    def _missing_channels(self, missing, available):
        """A block without a channel the settings name (or without any response): bad
        input, and WARN naming the missing and the available channels while blocks keep
        lacking them. The source is alive, so this is not STALE 'no input'."""
        p, js = self.p, self.p['input_type'] == 'joint_state'

        def origin(c):
            if not js and c == p['time_channel']:
                return 'time_channel'
            if c in self._inputs():
                return 'input_joint' if js else 'input_channel'
            if js or c in (p['response_channels'] or []):
                return 'joint_names' if js else 'response_channels'
            return 'a response of the first block'
        head = ('missing channel(s) ' + ', '.join(f'{c} ({origin(c)})' for c in missing)
                if missing else 'no response channel in the block')
        text = f'{head}; the stream carries {", ".join(available) or "no channel"}'
        self._missing = text
        self.input_rate.seen()
        self.bad.report('missing_channel', text)

    def _check_rate(self, fs):
        """The settings against the stream's rate ``fs`` (Hz), at its first block at that
        rate: a band or baseline above Nyquist (refused at configure when sample_rate_hz
        is given), or a given sample_rate_hz the stream does not have, is WARN with the
        reason for as long as the stream stays at that rate; the analysis goes on below
        Nyquist."""
        self._rate_checked = fs
        fs = float(f'{fs:.5g}')    # epoch stamps leave ~1e-5 jitter in a learnt rate
        p = self.p
        why = [nyquist_reasons(fs, band_of(p), p['baseline_hz'])[1]]
        given = p['sample_rate_hz']
        if given and abs(fs - given) > RATE_TOLERANCE * given:
            why.insert(0, f'the stream is at {fs:g} Hz, sample_rate_hz says {given:g} Hz '
                          '(the settings were checked for that rate)')
        why = '; '.join(w for w in why if w)
        if why:
            self.setting_conflicts += 1
            self.get_logger().warning(f'settings against the stream: {why}')
        self._conflict = why

    def _accept(self, t, data, resp_names, missing=None):
        """Check a block (diagnostics.stream) and queue it for analysis; True if accepted.
        ``missing``: per channel samples dropped as NaN/inf before it (sensor health)."""
        last_t = self.stream.last_t
        v = self.stream.check(t, data)
        if not v.accepted:
            self.bad.report(v.reason, v.detail)
            return False
        lost = v.non_finite
        if lost is not None:   # kept: gaps of those channels only (the monitor bridges them)
            names = self._inputs()[:data.shape[1] - len(resp_names)] + list(resp_names)
            self.bad.report('non_finite', 'NaN/inf sample(s) in ' + ', '.join(
                f'{names[c]} ({lost[c]})' for c in np.flatnonzero(lost))
                + ': gaps of those channels only, the block kept')
        if v.sample_rate_hz and v.sample_rate_hz != self._rate_checked:
            self._check_rate(v.sample_rate_hz)
        if v.restart:     # a source restarted (or a bag looped): the baseline stays
            self.get_logger().info(f'input time went back {last_t - t[0]:.3f} s: '
                                   'new stream, baseline kept')
        if v.rate_change:
            self.get_logger().warning(f'sample rate now {v.sample_rate_hz:.6g} Hz (lasted '
                                      'several blocks): baseline and level kept')
        self.input_rate.tick(len(t))
        self.blocks_received += 1
        job = (t, data, tuple(resp_names), v.sample_rate_hz, missing)
        if not self.queue.admit(t, data, lambda: self._lane.put(job)):
            self._last_drop_wall = time.monotonic()
            self.bad.report('analysis_overload', 'analysis queue full, block dropped')
        return True

    # -- analysis (the process's worker thread) -----------------------------------------
    def _run_job(self, job):
        t, data, resp, fs, missing = job
        self.queue.taken(t, data)
        try:
            self._analyse_block(t, data, resp, fs, missing)
        except Exception as exc:  # never die on data: report, fresh windows; the
            self.bad.report('analysis_error', repr(exc))  # baseline and level stay
            with self.lock:
                if self.monitor is not None:
                    self.monitor.reset_stream()
                n = self._failing[0] + 1 if self._failing else 1
                self._failing = (n, ' '.join(str(exc).split()) or repr(exc))
        self.gap_tracker.seen(t)

    def _analyse_block(self, t, data, resp, fs, missing=None):
        """Feed one accepted block at the stream's rate ``fs`` (Hz, None while unknown)
        to the monitor, made or re-derived for the stream first (``missing``: per channel
        NaN/inf samples dropped before it, told to sensor health)."""
        with self.lock:
            if self._reset_after_t is not None and t[0] > self._reset_after_t:
                self._reset_after_t = None
                if self.monitor is not None:
                    self.monitor.reset_baseline()
                self.last_result = None
        results = []
        fresh = False                 # a new or re-derived monitor: no sample before
        with self.lock:
            m = self.monitor
            if fs is None and m is None:
                return
            fs = fs or self.monitor_rate_hz
            n_inputs = data.shape[1] - len(resp)
            rebuild = (m is None or m.n_responses != len(resp) or m.n_inputs != n_inputs
                       or self._resp != resp)
            if not rebuild and fs != self.monitor_rate_hz:
                # a lasting rate change (diagnostics.stream): settings derived again,
                # the baseline and the level kept
                self.monitor = m = m.resampled(self._config(fs))
                self.get_logger().info(f'analysis configuration: {m.cfg.summary()}')
                self.monitor_rate_hz = fs
                fresh = True
            if rebuild:
                if m is not None:
                    self.get_logger().info(f'input changed ({fs:.1f} Hz, {len(resp)} responses): '
                                           'analysis restarts, baseline relearned')
                names = self._inputs()[:n_inputs] + list(resp)
                self.monitor = m = ModalMonitor(len(resp), n_inputs, self._config(fs),
                                                channel_names=names)
                self.get_logger().info(f'analysis configuration: {m.cfg.summary()}')
                self.monitor_rate_hz = fs
                self._resp = resp
                fresh = True
            fs = self.monitor_rate_hz
            before = self.last_result.level if self.last_result is not None else None
            cpu0 = time.thread_time()
            overflows = m.overflow_pieces
            # a batch of JointState samples may miss some: pieces between the gaps
            for piece in self.gap_tracker.split(t, fs, fresh):
                a, b = piece.start, piece.stop
                if piece.event == 'restart':    # fresh windows, baseline and tracks kept
                    m.reset_stream()
                elif piece.event == 'gap':      # only a partial segment goes
                    m.gap()
                    self.get_logger().info(f'time gap of {piece.gap_s:.4f} s in the input '
                                           f'({self.gap_tracker.gaps} so far)',
                                           throttle_duration_sec=5.0)
                results += m.add(data[a:b], t[a], missing if a == 0 else None)
            if m.overflow_pieces > overflows:
                self.bad.report('numeric_overflow', m.last_overflow)
            if results:
                self.last_result = results[-1]
                self._failing = None
            if m.window_choice and m.window_choice != self._window_choice_said:
                self._window_choice_said = m.window_choice     # said once
                self.get_logger().info(f'{m.window_choice}; analysis configuration: '
                                       f'{m.cfg.summary()}')
            # this thread's CPU on the monitor per stream second (shared by the whole
            # host: what sizes a fleet), over the last CPU_SPAN_S of stream
            recent, span = self._cpu_recent, len(t) / fs
            recent.append((span, time.thread_time() - cpu0))
            self._cpu_span_s += span
            while len(recent) > 1 and self._cpu_span_s - recent[0][0] >= CPU_SPAN_S:
                self._cpu_span_s -= recent.popleft()[0]
        for r in results:
            if before is not None and r.level != before:
                self.get_logger().info(
                    f'{NAMES[before]} -> {NAMES[r.level]} at stream time {r.t_end_s:.3f} s '
                    f'(window {r.length_s:.1f} s{", restarted" if r.restarted else ""}, '
                    f'max |shift| {r.severity:.2f} %)')
            before = r.level
        if results:
            self._publish_results(results[-1])
        for r in results:
            r.spectra = None   # a window's spectra (~2 MB at 5 kHz) are not kept past it

    # -- outputs -------------------------------------------------------------------------
    def _publish_results(self, r):
        rows = [[t.index + 1, t.freq_hz, t.damping_ratio, t.baseline_hz,
                 t.shift_percent, t.stiffness_ratio, float(t.is_new), float(t.multiplicity)]
                for t in r.report.modes]
        if rows:
            self.pub_modes.publish(table_to_msg(
                rows, ['mode', 'freq_hz', 'damping_ratio', 'baseline_hz', 'shift_percent',
                       'stiffness_ratio', 'is_new', 'multiplicity'], row_label='modes'))
        m = self.monitor
        # the FRF table (~0.4 MB per hop at 5 kHz) only when someone takes it (a recorder,
        # a plot): a fleet's hundred monitors would otherwise serialise 40 MB/s for nobody
        if m is None or not m.has_input or not self.pub_frf.get_subscription_count():
            return
        cs = r.spectra
        band = (cs.freqs_hz >= m.cfg.band_hz[0]) & (cs.freqs_hz <= m.cfg.band_hz[1])
        # H1 of every input (H = G_yx G_xx^-1) and the multiple coherence of each response
        H, coh = cs.frf([m.inp] if m.n_inputs == 1 else m.inp, m.outs, band)
        cols, data = ['freq_hz'], [cs.freqs_hz[band]]
        ins = self._inputs()
        for k, name in enumerate(self._resp):
            for j in range(m.n_inputs):   # one input: '<resp>_magnitude' as before
                col = name if m.n_inputs == 1 else f'{name}_per_{ins[j]}'
                cols += [f'{col}_magnitude', f'{col}_phase_rad']
                data += [np.abs(H[:, k, j]), np.angle(H[:, k, j])]
            cols.append(f'{name}_coherence')
            data.append(coh[:, k])
        self.pub_frf.publish(table_to_msg(np.column_stack(data), cols, row_label='bins'))

    def status(self):
        """The node's overall DiagnosticStatus as of now, merged from its task statuses
        (cm_base.status.merge_tasks); /diagnostics carries one status per task."""
        return self.updater.summary()

    def _modal_task(self, st):
        """The tracked modes, the analysis and its configuration; the level of the tracking."""
        with self.lock:
            r, m = self.last_result, self.monitor
            fs = self.monitor_rate_hz
        # settings the stream rules out and channels it lacks lead: never a plain OK
        conflict, missing = self._conflict, self._missing
        st.add('stream_setting_conflicts', self.setting_conflicts)
        if conflict:
            st.summary(Level.WARN, conflict)
            st.add('stream_setting_conflict', conflict)
        if missing:
            st.summary(Level.WARN, missing)
            st.add('missing_channels', missing)
        if r is not None:
            for t in r.report.modes:
                i = t.index + 1
                st.add(f'mode_{i}_hz', float(t.freq_hz))
                st.add(f'mode_{i}_baseline_hz', float(t.baseline_hz))
                st.add(f'mode_{i}_shift_percent', float(t.shift_percent))
                st.add(f'mode_{i}_damping_ratio', float(t.damping_ratio))
                # standard uncertainty of this window's estimate (monitor.window_uncertainty_hz)
                st.add(f'mode_{i}_freq_std_hz', float(t.freq_std_hz))
                if t.is_new:
                    st.add(f'mode_{i}_new', True)
            for row in r.mode_rows():       # uncertainties, MAC, the sequential test
                i = row['mode']
                for k in ('damping_std', 'mac_baseline', 'sequential_baseline_hz',
                          'baseline_std_error_hz', 'shift_sigma', 'statistic'):
                    st.add(f'mode_{i}_{k}', float(row[k]))
                st.add(f'mode_{i}_message', row['message'])
            # harmonic lines (diagnostics.harmonics): reported, never tracked as modes
            st.add('harmonic_count', len(r.harmonics))
            for i, row in enumerate(r.harmonic_rows(), 1):
                for k in ('kind', 'frequency_hz', 'amplitude', 'kurtosis'):
                    st.add(f'harmonic_{i}_{k}', row[k])
            common = r.sequential.get('common')
            if common:
                st.add('common_shift_percent', float(common['shift']))
                st.add('common_shift_statistic', float(common['statistic']))
            st.add('stiffness_ratio_estimate', float(r.report.stiffness_ratio_estimate()))
            st.add('max_abs_shift_percent', float(r.severity))
            st.add('window_length_s', float(r.length_s))
            st.add('analysis_ms', float(r.compute_s * 1e3))
            # stream times (s since the epoch), exact: make_status writes floats round-trip
            st.add('window_end_s', float(r.t_end_s))
            since = None if m is None else m.level_since_s
            st.add('level_since_s', float('nan') if since is None else float(since))
        else:
            st.add('stiffness_ratio_estimate', float('nan'))
        st.add('windows_analysed', m.windows_analysed if m is not None else 0)
        st.add('hops_steady', m.hops_steady if m is not None else 0)
        st.add('input_rate_hz', float(fs) if fs else 0.0)
        st.add('method', m.method if m is not None else self.p['method'])
        if m is not None:
            st.values.update(m.cfg.as_values())       # the configuration in effect
        # the live thresholds (config_* holds those the monitor was built with)
        st.add('warn_shift_percent', float(self.p['warn_shift_percent']))
        st.add('error_shift_percent', float(self.p['error_shift_percent']))
        st.add('blocks_received', self.blocks_received)
        st.add('analysis_backlog_blocks', self._lane.qsize())
        st.add('analysis_backlog_mb', self.queue.queued_bytes / 1e6)
        st.add('time_gaps', self.gap_tracker.gaps)
        st.add('stream_restarts', self.stream.restarts)
        st.add('sample_rate_changes', self.stream.rate_changes)
        st.add('input_lost_s', float(self.gap_tracker.lost_s))
        if m is not None and m.static_blind_reason():
            st.summary(Level.WARN, 'blind: ' + m.static_blind_reason())
        elif r is not None and r.blind:
            st.summary(Level.WARN, 'blind: ' + r.blind)
            st.add('blind_reason', r.blind)
        elif r is None or not r.report.baseline_ready:
            done = 0 if r is None or m is None else m.tracker.learning_windows
            need = m.cfg.baseline_windows if m is not None else self.p['baseline_windows']
            failing = self._failing
            if failing is not None:     # learning cannot progress: never OK
                st.add('analysis_failing_reason', failing[1])
                st.summary(Level.WARN, f'cannot learn the baseline ({done}/{need or "?"} '
                                       f'windows): analysis failed {failing[0]} time(s) in a '
                                       f'row: {failing[1]}')
            else:
                st.summary(Level.OK, f'learning baseline ({done}/{need or "?"} windows)'
                           + ('' if r is None or not r.harmonics else
                              '; ' + r.harmonic_words()))
        else:
            st.summary(Level(r.level), self._words(r))
        self._coverage(st, r, m)      # after: a blind reason leads the message

    def _sensor_task(self, st):
        """Sensor health (diagnostics.sensor_health): WARN naming each channel set aside
        from the identification and why, while it is; OK when every channel is healthy."""
        with self.lock:
            h = None if self.monitor is None else self.monitor.health
            texts = [] if h is None else h.texts()
            faulty = [] if h is None else [h.names[c] for c in h.faulty()]
            judged = [] if h is None else h.names
        st.add('sensor_health', 'WARN' if texts else 'OK')
        st.add('sensor_channels', ','.join(judged))     # the rows of the report's strip
        st.add('sensor_faulty_channels', ','.join(faulty))
        st.add('sensor_faults', '; '.join(texts))
        if texts:
            st.summary(Level.WARN, '; '.join(texts))

    def _load_task(self, st):
        """Whether the analysis keeps up: the stream time waiting in its queue (late is
        not lost: a replay at 15x queues seconds of data for a moment), WARN once more
        than a whole analysis window waits (the levels then describe data older than
        any window now in the queue: the process cannot keep up), and WARN for a
        while after a block was dropped (the windows then hold fewer segments; they are
        analysed as they are, with gaps, never read as a shift)."""
        backlog_s = self.queue.backlog_s() if self._lane.qsize() else 0.0
        st.add('analysis_backlog_s', float(backlog_s))
        with self.lock:
            span, cpu = self._cpu_span_s, sum(x[1] for x in self._cpu_recent)
        st.add('analysis_cpu_ms_per_s', 1e3 * cpu / span if span > 0 else 0.0)
        if backlog_s > self.p['window_s']:
            st.summary(Level.WARN, f'analysis behind the input by {backlog_s:.1f} s '
                                   '(more than one window: this process cannot keep up)')
        drop = self._last_drop_wall
        if drop is not None and time.monotonic() - drop < DROP_WARN_HOLD_S:
            n = self.bad.counts.get('analysis_overload', 0)
            st.summary(Level.WARN, f'analysis overloaded: {n} block(s) dropped so far, '
                                   'windows thinned')

    @staticmethod
    def _coverage(st, r, m):
        """The surveyed modes the band leaves out (monitor.coverage_gaps): named in the
        key/values and the message, WARN unless the band was given (then said at OK)."""
        gaps = [] if r is None else r.coverage
        st.add('coverage_untracked', len(gaps))
        if m is not None and m.window_choice:
            st.add('coverage_window_choice', m.window_choice)
        for i, g in enumerate(gaps, 1):
            st.add(f'coverage_{i}_hz', float(g.peak.freq_hz))
            st.add(f'coverage_{i}_prominence_db', float(g.peak.prominence_db))
            st.add(f'coverage_{i}_close_pair', bool(g.peak.close_pair))
            st.add(f'coverage_{i}_window_needed_s', float(g.window_needed_s))
            st.add(f'coverage_{i}_message', g.message)
        left_out = [g for g in gaps if not g.excluded]
        if left_out:
            st.summary(Level.WARN, 'coverage: ' + coverage_words(left_out))
        elif gaps:
            st.summary(Level.OK, 'coverage: ' + coverage_words(gaps))

    @staticmethod
    def _words(r):
        seen = [t for t in r.report.modes if not t.is_new and np.isfinite(t.freq_hz)]
        if not seen:
            return 'no tracked mode seen in the last windows'
        worst = max(seen, key=lambda t: abs(t.shift_percent))
        text = (f'mode {worst.index + 1} at {worst.freq_hz:.2f} Hz, shift '
                f'{worst.shift_percent:+.2f} % (stiffness ratio {r.report.stiffness_ratio_estimate():.3f})')
        level = r.level if r.tracking_level is None else r.tracking_level
        if level == Level.ERROR:
            text = 'crack suspected: ' + text
        elif level == Level.WARN:
            text = 'stiffness change: ' + text
        else:
            text = 'modes at baseline: ' + text
        if r.report.new_modes:
            text += '; new mode(s) at ' + ', '.join(f'{t.freq_hz:.2f} Hz' for t in r.report.new_modes)
        held = r.persistent_words()
        lines = r.harmonic_words()
        return text + ('; ' + held if held else '') + ('; ' + lines if lines else '')

    def _on_reset(self, request, response):
        """~/reset_baseline (Trigger carries no token: refused while locked)."""
        if self.params.locked:
            response.success = False
            response.message = ('locked (lock_detection): set reset_baseline:=true together '
                                'with unlock_token (set_parameters_atomically)')
            self.audit_refused(f'reset_baseline (service): {response.message}')
            return response
        self._reset('service')
        response.success = True
        response.message = 'baseline cleared; learning from the next windows'
        return response

    def _reset(self, origin):
        """Forget the baseline (the service or the reset_baseline parameter; audited).

        The analysis (and the DDS reader queue) may lag the input: the new baseline is
        learnt from data stamped after now on the node's clock (the publisher's /clock
        with use_sim_time). A stream whose stamps are far from that clock (a replay on
        wall time) resets after the newest block received instead."""
        if not self.configured:
            self.audit(f'reset_baseline ({origin}): nothing learnt (unconfigured)')
            return
        now = self.get_clock().now().nanoseconds * 1e-9
        with self.lock:
            last, r = self.stream.last_t, self.last_result
            if last is None:
                self._reset_after_t = -np.inf
            elif abs(now - last) > 60.0:
                self._reset_after_t = last
            else:
                self._reset_after_t = max(now, last)
            self.last_result = None
        was = 'none learnt' if r is None or not r.report.baseline_ready else \
            f'{NAMES[r.level]}, max |shift| {r.severity:.2f} %'
        self.audit(f'reset_baseline ({origin}): baseline ({was}) -> cleared, learning again')


def main(argv=None):
    doc = __doc__ + '\n' + TABLE.help_text()
    return run_node(DiagnosticsNode, 'diagnostics', doc, argv)


if __name__ == '__main__':
    raise SystemExit(main())
