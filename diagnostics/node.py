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

Parameters: listed below (--help), with defaults and ranges.

Levels: OK / WARN (a shift beyond warn_shift_percent, or a new mode) / ERROR (beyond
error_shift_percent) / STALE (no input for stale_timeout_s of wall time). Bad input
(wrong layout, missing channel, NaN, non-monotonic time, empty block) is counted,
reported in the status and skipped. Analysis runs on the process's analysis worker
(condition_monitoring_sim.workers: one thread shared by every node a node_host holds), so
the subscription callback only parses and queues.
"""
import collections
import threading
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from condition_monitoring_sim.messages import (LayoutError, msg_to_table,
                                               table_to_msg, time_to_seconds)
from condition_monitoring_sim.node_utils import (BadInputCounter, ManagedNode, NodeParameters,
                                                 Updater, default_hardware_id, run_node)
from condition_monitoring_sim.status import (MODAL_TRACKING, BadInputTask, FunctionTask,
                                             InputRateTask, Level)
from condition_monitoring_sim.workers import analysis_worker
from diagnostics.detector import NAMES
from diagnostics.monitor import ModalMonitor, MonitorConfig
from diagnostics.node_params import TABLE

DROP_WARN_HOLD_S = 10.0   # WARN this long (wall) after the analysis queue dropped a block
RESTART_JUMP_S = 1.0   # input time going back further than this is a new stream, not bad input
CPU_SPAN_S = 10.0      # analysis_cpu_ms_per_s: over the blocks of this much recent stream
BAD_INPUT_REASONS = ('layout', 'missing_channel', 'non_finite', 'non_monotonic_time', 'empty_block')


def _span_s(t):
    """Stream seconds a block of sample times covers (n samples = n steps)."""
    return float(t[-1] - t[0]) * len(t) / (len(t) - 1) if len(t) > 1 else 0.0


class DiagnosticsNode(ManagedNode):
    """configure: subscriptions, publishers, a lane on the analysis worker (state starts afresh);
    activate: input accepted and statuses published; deactivate: input ignored, nothing
    published (the baseline is kept); cleanup: all released, the baseline forgotten."""

    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy Node options (parameter_overrides, cli_args, ...), e.g. from node_host
        super().__init__('diagnostics', **node_kwargs)
        self.params = NodeParameters(self, TABLE, apply=self._apply_change,
                                     configured=self.is_configured)
        self.lock = threading.Lock()
        self.monitor = None

    # -- lifecycle ----------------------------------------------------------------------
    def configure_node(self, p):
        # Small matrices only: BLAS threads cost far more than they give on a shared machine
        # (measured 8x slower per window under load): one BLAS thread in this process
        from threadpoolctl import threadpool_limits
        self._blas_limit = threadpool_limits(limits=1, user_api='blas')
        self.bad = BadInputCounter(self.get_logger())
        self.monitor = None
        self.monitor_rate_hz = None
        self.last_result = None
        self.blocks_received = 0
        self.gaps = 0
        self.stream_restarts = 0        # input time jumped back by more than RESTART_JUMP_S
        self.lost_s = 0.0               # stream time missing in the gaps (s)
        self._last_t = None              # last accepted sample time (callback thread)
        self._last_drop_wall = None      # wall time of the last block the queue dropped
        self._js_rows, self._js_times = [], []
        self._auto_resp = None           # response channels fixed by the first good block
        self._resp = None                # response channels of the current monitor
        self._reset_after_t = None       # pending ~/reset_baseline: applies after this time
        self._job_last_t = None          # last sample time the analysis has seen
        self._cpu_recent = collections.deque()   # (stream s, CPU s) of the recent blocks
        self._cpu_span_s = 0.0                   # their stream seconds
        # bytes in the queue: a count alone does not bound memory (1 s blocks are 280 kB)
        self._queued_bytes = 0
        self._queued_s = 0.0             # stream seconds in the queue
        self._queue_lock = threading.Lock()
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
        self.updater.add(FunctionTask('analysis load', self._load_task))
        self.updater.add(self.input_rate)
        self.updater.add(BadInputTask(self.bad, always=BAD_INPUT_REASONS))
        self.updater.start(p['publish_period_s'])   # wall clock: STALE shows when /clock stops
        self._lane = analysis_worker().lane(self._run_job, p['queue_blocks'])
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

    def _config(self, sample_rate_hz):
        p = self.p

        def given(name):          # 0 = derive it from the stream (monitor.derive_settings)
            return p[name] or None
        band = None
        if p['band_min_hz'] or p['band_max_hz']:
            band = (p['band_min_hz'], p['band_max_hz'] or 0.4 * sample_rate_hz)
        return MonitorConfig(
            sample_rate_hz=sample_rate_hz, nperseg=given('nperseg'), overlap=p['overlap'],
            window_s=p['window_s'], fast_window_s=given('fast_window_s'), hop_s=given('hop_s'),
            band_hz=band, method=p['method'], lscf_max_order=given('lscf_max_order'),
            ssi_max_order=given('ssi_max_order'), ssi_block_rows=given('ssi_block_rows'),
            significance_alpha=p['significance_alpha'],
            warn_shift_percent=p['warn_shift_percent'],
            error_shift_percent=p['error_shift_percent'], raise_windows=p['raise_windows'],
            clear_windows=p['clear_windows'], hysteresis=p['hysteresis'],
            baseline_windows=given('baseline_windows'),
            baseline_hz=list(p['baseline_hz']) if p['baseline_hz'] else None,
            change_percent=p['change_percent'], steady_hops=p['steady_hops'],
            hop_phase=p['hop_phase'])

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
        try:
            cols = [d.label for d in msg.layout.dim][1:2]
            names = [c.strip() for c in cols[0].split(',')] if cols else []
            tc, ins, resp = self._columns(names)
            table, names = msg_to_table(msg, require=[tc] + ins + resp)
        except LayoutError as exc:
            text = str(exc)
            reason = ('missing_channel' if text.startswith('missing') else
                      'empty_block' if text.startswith('empty') else 'layout')
            self.bad.report(reason, text)
            return
        if not resp:
            self.bad.report('missing_channel', 'no response channel in the block')
            return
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
            self.bad.report('missing_channel', 'joint(s) ' + ', '.join(missing))
            return
        try:
            resp = np.asarray(getattr(msg, p['joint_field']), float)
            row = [resp[names.index(j)] for j in p['joint_names']]
            if ins:
                inp = np.asarray(getattr(msg, p['input_field']), float)
                row = [inp[names.index(j)] for j in ins] + row
        except IndexError:
            self.bad.report('layout', f'{p["joint_field"]}/{p["input_field"]} shorter than name')
            return
        self._js_rows.append(row)
        self._js_times.append(time_to_seconds(msg.header.stamp))
        if len(self._js_rows) >= 50:
            rows, times = np.array(self._js_rows), np.array(self._js_times)
            self._js_rows, self._js_times = [], []
            self._accept(times, rows, list(p['joint_names']))

    def _accept(self, t, data, resp_names):
        """Check a block and queue it for analysis; True if accepted."""
        if len(t) == 0:
            self.bad.report('empty_block', 'no samples')
            return False
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(data))):
            self.bad.report('non_finite', 'NaN or infinite sample')
            return False
        dt = np.diff(t)
        if np.any(dt <= 0):
            self.bad.report('non_monotonic_time', f'time goes back near {t[0]:.6f} s')
            return False
        if self._last_t is not None and t[0] <= self._last_t:
            if self._last_t - t[0] < RESTART_JUMP_S:
                self.bad.report('non_monotonic_time', f'time goes back near {t[0]:.6f} s')
                return False
            # a source restarted (or a bag looped): a new stream, the baseline stays
            self.stream_restarts += 1
            self.get_logger().info(f'input time went back {self._last_t - t[0]:.3f} s: '
                                   'new stream, baseline kept')
        self._last_t = float(t[-1])
        self.input_rate.tick(len(t))
        self.blocks_received += 1
        nbytes = t.nbytes + data.nbytes
        with self._queue_lock:
            room = (self._queued_bytes + nbytes <= self.p['queue_mb'] * 1e6
                    and self._lane.put((t, data, tuple(resp_names))))
            if room:      # the job waits for _queue_lock before it takes these back
                self._queued_bytes += nbytes
                self._queued_s += _span_s(t)
        if not room:
            self._last_drop_wall = time.monotonic()
            self.bad.report('analysis_overload', 'analysis queue full, block dropped')
        return True

    # -- analysis (the process's worker thread) -----------------------------------------
    def _run_job(self, job):
        t, data, resp = job
        with self._queue_lock:
            self._queued_bytes -= t.nbytes + data.nbytes
            self._queued_s -= _span_s(t)
        try:
            self._analyse_block(t, data, resp, self._job_last_t)
        except Exception as exc:  # never die on data; report and restart the stream
            self.bad.report('analysis_error', repr(exc))
            with self.lock:
                self.monitor = None
        self._job_last_t = float(t[-1])

    def _analyse_block(self, t, data, resp, last_t):
        with self.lock:
            if self._reset_after_t is not None and t[0] > self._reset_after_t:
                self._reset_after_t = None
                if self.monitor is not None:
                    self.monitor.reset_baseline()
                self.last_result = None
        # Pieces of the block without gaps (a batch of JointState samples may miss some).
        pieces = [(0, len(t))]
        if len(t) > 2:
            d = np.diff(t)
            cut = (np.flatnonzero(d > 1.5 * np.median(d)) + 1).tolist()
            pieces = list(zip([0] + cut, cut + [len(t)]))
        a, b = max(pieces, key=lambda p: p[1] - p[0])
        fs = None
        if b - a > 1:
            # span of a gap-free piece, not a median of steps: epoch stamps (~1e9 s) carry
            # only ~2e-7 s resolution, 0.1 % of one 5 kHz step but 1e-5 over 100 steps
            fs = (b - a - 1) / float(t[b - 1] - t[a])
        elif last_t is not None:
            fs = 1.0 / (t[0] - last_t)
        results = []
        with self.lock:
            m = self.monitor
            if fs is None and m is None:
                return
            if m is not None and (fs is None or b - a < 10):
                fs = self.monitor_rate_hz   # too few steps to tell a rate change
            n_inputs = data.shape[1] - len(resp)
            rebuild = (m is None or abs(fs - self.monitor_rate_hz) > 0.01 * self.monitor_rate_hz
                       or m.n_responses != len(resp) or m.n_inputs != n_inputs
                       or self._resp != resp)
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
                last_t = None
            fs = self.monitor_rate_hz
            before = self.last_result.level if self.last_result is not None else None
            cpu0 = time.thread_time()
            for a, b in pieces:
                prev = last_t if a == 0 else t[a - 1]
                if prev is not None and t[a] <= prev:   # restarted stream: fresh windows,
                    m.reset_stream()                    # baseline and tracks kept
                elif prev is not None and t[a] - prev > 1.5 / fs:
                    self.gaps += 1        # e.g. blocks lost upstream: only a partial segment goes
                    self.lost_s += t[a] - prev - 1.0 / fs
                    m.gap()
                    self.get_logger().info(f'time gap of {t[a] - prev:.4f} s in the input '
                                           f'({self.gaps} so far)', throttle_duration_sec=5.0)
                results += m.add(data[a:b], t[a])
            if results:
                self.last_result = results[-1]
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
        """The DiagnosticStatus as of now, made by the updater's tasks."""
        return self.updater.status()

    def _modal_task(self, st):
        """The tracked modes, the analysis and its configuration; the level of the tracking."""
        with self.lock:
            r, m = self.last_result, self.monitor
            fs = self.monitor_rate_hz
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
        st.add('blocks_received', self.blocks_received)
        st.add('analysis_backlog_blocks', self._lane.qsize())
        st.add('analysis_backlog_mb', self._queued_bytes / 1e6)
        st.add('time_gaps', self.gaps)
        st.add('stream_restarts', self.stream_restarts)
        st.add('input_lost_s', float(self.lost_s))
        if m is not None and m.static_blind_reason():
            st.summary(Level.WARN, 'blind: ' + m.static_blind_reason())
        elif r is not None and r.blind:
            st.summary(Level.WARN, 'blind: ' + r.blind)
            st.add('blind_reason', r.blind)
        elif r is None or not r.report.baseline_ready:
            done = 0 if r is None or m is None else m.tracker.learning_windows
            need = m.cfg.baseline_windows if m is not None else self.p['baseline_windows']
            st.summary(Level.OK, f'learning baseline ({done}/{need or "?"} windows)')
        else:
            st.summary(Level(r.level), self._words(r))

    def _load_task(self, st):
        """Whether the analysis keeps up: the stream time waiting in its queue (late is
        not lost: a replay at 15x queues seconds of data for a moment), WARN once more
        than a whole analysis window waits (the levels then describe data older than
        any window now in the queue: the process cannot keep up), and WARN for a
        while after a block was dropped (the windows then hold fewer segments; they are
        analysed as they are, with gaps, never read as a shift)."""
        with self._queue_lock:
            backlog_s = max(0.0, self._queued_s) if self._lane.qsize() else 0.0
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
    def _words(r):
        seen = [t for t in r.report.modes if not t.is_new and np.isfinite(t.freq_hz)]
        if not seen:
            return 'no tracked mode seen in the last windows'
        worst = max(seen, key=lambda t: abs(t.shift_percent))
        text = (f'mode {worst.index + 1} at {worst.freq_hz:.2f} Hz, shift '
                f'{worst.shift_percent:+.2f} % (stiffness ratio {r.report.stiffness_ratio_estimate():.3f})')
        if r.level == Level.ERROR:
            text = 'crack suspected: ' + text
        elif r.level == Level.WARN:
            text = 'stiffness change: ' + text
        else:
            text = 'modes at baseline: ' + text
        if r.report.new_modes:
            text += '; new mode(s) at ' + ', '.join(f'{t.freq_hz:.2f} Hz' for t in r.report.new_modes)
        held = r.persistent_words()
        return text + ('; ' + held if held else '')

    def _on_reset(self, request, response):
        # The analysis (and the DDS reader queue) may lag the input: the new baseline is
        # learnt from data stamped after now on the node's clock (the publisher's /clock
        # with use_sim_time). A stream whose stamps are far from that clock (a replay on
        # wall time) resets after the newest block received instead.
        now = self.get_clock().now().nanoseconds * 1e-9
        with self.lock:
            last = self._last_t
            if last is None:
                self._reset_after_t = -np.inf
            elif abs(now - last) > 60.0:
                self._reset_after_t = last
            else:
                self._reset_after_t = max(now, last)
            self.last_result = None
        response.success = True
        response.message = 'baseline cleared; learning from the next windows'
        self.get_logger().info(response.message)
        return response


def main(argv=None):
    doc = __doc__ + '\n' + TABLE.help_text()
    return run_node(DiagnosticsNode, 'diagnostics', doc, argv)


if __name__ == '__main__':
    raise SystemExit(main())
