"""compactor_sim: a vibratory roller compacting a cellular ground next to a wall.

Steps the soil model of compactor_sim (seed paper 2, Mirosław et al.) with a
drum, in fixed-setting or smart mode, on simulated time paced by
real_time_factor (0 = as fast as possible; /clock published if publish_clock).

Publishes (relative names):
  compactor/density            sensor_msgs/Image 32FC1, density kg/m^3, rows = depth
  compactor/state              std_msgs/Float64MultiArray, labelled scalars (units):
                               time (s, ROS time), position (m), frequency (Hz),
                               amplitude (mm), force (N), mean_density (kg/m^3),
                               degree_of_compaction (rho/rho_max), cmv, kb (MN/m),
                               settlement (mm), energy (J, delivered to the ground),
                               wall_ppv (mm/s, 0 without a wall), pass,
                               liftoff (0..1), smart_mode (0/1), drum_mode (0 contact,
                               1 partial lift-off, 2 double jump, 3 chaotic); cmv, kb,
                               liftoff, drum_mode from the last steady window (whole
                               exciter cycles, no run-up/turnaround, never the first), NaN
                               before one; energy_dissipated (J, of the energy, the part
                               dissipated in the ground)
  compactor/drum_acceleration  std_msgs/Float64MultiArray block, columns time,
                               drum_acceleration (m/s^2), drum_displacement (m),
                               contact_force (N)
  /diagnostics                 diagnostic_msgs/DiagnosticArray: compacting | target reached |
                               over-compaction | lift-off | wall limit

Parameters: listed below (--help), from compactor_sim/node_params.py.
"""
import threading

from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray

from cm_base.messages import scalars_to_msg, seconds_to_time, table_to_msg
from cm_base.node_utils import (ManagedNode, NodeParameters, PacedLoop, Updater,
                                run_node)
from cm_base.status import COMPACTION, FunctionTask, Level
from compactor_sim.drum import Settings
from compactor_sim.node_params import TABLE
from compactor_sim.runtime import ACCEL_COLUMNS, CompactorRun

PERIOD_S = 0.01        # simulated time per loop step


class CompactorNode(ManagedNode):
    """configure builds the ground and the machine (and, started smart, calibrates: a few
    seconds); activate runs the simulation; deactivate holds it; cleanup drops it."""

    def __init__(self):
        super().__init__('compactor_sim')
        self.run = self.loop = None
        self.rates = {}
        self.params = NodeParameters(self, TABLE, apply=self._apply_change,
                                     configured=self.is_configured)

    def configure_node(self, v):
        cfg = self._cfg = self.params.config()     # ValueError: the core's reason
        req = cfg.request()
        settings = Settings(req['frequency_hz'], req['amplitude_mm'], req['speed_m_s'])
        self.rates = dict(cfg.rates_hz)
        self.run = CompactorRun(cfg.run, settings, smart=False, target=req['target'],
                                ppv_limit_mm_s=req['ppv_limit_mm_s'],
                                liftoff_limit=req['liftoff_limit'])
        # The smart mode's calibration strips take seconds of CPU. Started smart, the node
        # calibrates at configure, so a graph activated together starts together (done on
        # the loop's thread, they starved the loop: the compactor's clock fell ~20 s behind
        # the gearbox's in the demo). Otherwise they run off the loop, ready for a switch.
        if req['smart']:
            self.get_logger().info('smart mode: calibrating the ground classes before the '
                                   'first step (a few seconds) ...')
            self.run.calibrate()
            self.run.request(smart=True)
        else:
            threading.Thread(target=self.run.calibrate, daemon=True, name='calibrate').start()
        lp = self.create_lifecycle_publisher
        self.pub_density = self.own(lp(Image, 'compactor/density', 10))
        self.pub_state = self.own(lp(Float64MultiArray, 'compactor/state', 10))
        self.pub_accel = self.own(lp(Float64MultiArray, 'compactor/drum_acceleration', 10))
        # the status, on sim time from the loop: '<ns>/compactor_sim: compaction'
        self.updater = Updater(self, COMPACTION)
        self.updater.add(FunctionTask('compaction', self._compaction_task))
        self.updater.start()
        self._due = {k: 0.0 for k in self.rates}
        self.loop = PacedLoop(self, self._step, PERIOD_S, real_time_factor=cfg.real_time_factor,
                              publish_clock=cfg.publish_clock, epoch_s=cfg.epoch_s or None,
                              held=self._held)
        self.own(self.loop.clock_publisher)
        self.loop.start()

    def activate_node(self):
        self.loop.wake()

    def release_node(self):
        if self.loop is not None:
            self.loop.stop()
        self.loop = self.run = None

    # -- parameters --------------------------------------------------------------
    def _apply_change(self, names, cfg):
        """Post-set (checked by the table): settings and targets to the run, pacing, rates."""
        if self.run is None:
            return          # unconfigured: used by the next configure
        old, self._cfg = self._cfg, cfg
        changed = cfg.changed_requests(old)
        if changed:
            self.run.request(**changed)
        self.rates = dict(cfg.rates_hz)
        if (cfg.real_time_factor, cfg.pause_at_s) != (old.real_time_factor, old.pause_at_s):
            self.loop.real_time_factor = cfg.real_time_factor
            self.loop.wake()

    # -- simulation loop (worker thread) ---------------------------------------
    def _held(self):
        if not self.active:
            return True
        if self.run.smart_wanted and self.run.classes is None:
            return True  # smart mode: the drum does not start before it knows its grounds
        p = self._cfg.pause_at_s
        return p >= 0 and self.run.sim.time_s >= p - 0.5 * self.run.sim.dt_s

    def _step(self):
        self.run.step(PERIOD_S)
        t = self.run.sim.time_s
        stamp = seconds_to_time(self.loop.epoch_s + t)
        if t >= self._due['accel']:
            self._due['accel'] = t + 1.0 / self.rates['accel']
            block = self.run.take_accel()
            if len(block):
                block[:, 0] += self.loop.epoch_s          # the sample's ROS time
                self.pub_accel.publish(table_to_msg(block, ACCEL_COLUMNS))
        if t >= self._due['state']:
            self._due['state'] = t + 1.0 / self.rates['state']
            st = self.run.state()
            st['time'] = self.loop.epoch_s + t
            self.pub_state.publish(scalars_to_msg(st))
        if t >= self._due['density']:
            self._due['density'] = t + 1.0 / self.rates['density']
            self.pub_density.publish(self._image(stamp))
        if t >= self._due['diag']:
            self._due['diag'] = t + 1.0 / self.rates['diag']
            self.updater.update(stamp)

    def _compaction_task(self, st):
        level, message, values = self.run.status()
        st.values.update(values)
        st.summary(Level[level], message)

    def _image(self, stamp):
        rho = self.run.density_field()
        img = Image()
        img.header.stamp = stamp
        img.header.frame_id = 'compactor_ground'
        img.height, img.width = rho.shape
        img.encoding = '32FC1'
        img.is_bigendian = 0
        img.step = rho.shape[1] * 4
        img.data = rho.astype('<f4').tobytes()
        return img


def main(argv=None):
    from compactor_sim.drum import use_wide_vectors
    use_wide_vectors()        # this process runs only the compactor (see its docstring)
    return run_node(CompactorNode, 'compactor_sim', __doc__ + '\n' + TABLE.help_text(), argv)


if __name__ == '__main__':
    raise SystemExit(main())
