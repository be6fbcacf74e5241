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

Parameters (ranges enforced; * = changeable at run time):
  grid_nx, grid_nz, soft_zone_to_m, wall_gap_m, fill_density_kg_m3, soft_density_kg_m3,
  drum_mass_kg, frame_mass_kg, publish_clock (default false), epoch_s   (read-only)
  pause_at_s* (-1 = never): hold the simulation at that sim time until raised
  frequency_hz*, amplitude_mm* (0 = off, else 0.3-2.0), speed_m_s*   fixed settings
  smart_mode*, target_degree_of_compaction*, wall_ppv_limit_mm_s*, liftoff_limit*
  real_time_factor*, state_rate_hz*, density_rate_hz*, accel_block_s*, diagnostics_rate_hz*
"""
import threading

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray

from condition_monitoring_sim.messages import (make_status, scalars_to_msg, seconds_to_time,
                                               table_to_msg)
from condition_monitoring_sim.node_utils import PacedLoop, accept, declare, refuse, run_node
from compactor_sim.drum import Settings
from compactor_sim.runtime import ACCEL_COLUMNS, CompactorRun, RunConfig

PERIOD_S = 0.01        # simulated time per loop step


class CompactorNode(Node):
    def __init__(self):
        super().__init__('compactor_sim')
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        cfg = RunConfig(
            nx=d('grid_nx', 60, 'cells along travel (0.2 m each)', 20, 400, read_only=True),
            nz=d('grid_nz', 12, 'cells in depth (0.1 m each)', 6, 60, read_only=True),
            soft_zone_to_m=d('soft_zone_to_m', 4.5, 'soft ground from the lane start to here (m)',
                             0.0, 80.0, read_only=True),
            wall_gap_m=d('wall_gap_m', 1.6, 'drum turning point before the wall (m)', 0.6, 10.0,
                         read_only=True),
            fill_rho_kg_m3=d('fill_density_kg_m3', 1560.0, 'initial density of the fill',
                             1450.0, 1900.0, read_only=True),
            soft_rho_kg_m3=d('soft_density_kg_m3', 1540.0, 'initial density of the soft zone',
                             1450.0, 1900.0, read_only=True),
            drum_mass_kg=d('drum_mass_kg', 3000.0, 'vibrating drum mass', 500.0, 20000.0,
                           read_only=True),
            frame_mass_kg=d('frame_mass_kg', 2500.0, 'frame load on the drum', 0.0, 20000.0,
                            read_only=True))
        if cfg.wall_gap_m + 2.0 > cfg.nx * 0.2:
            raise SystemExit('grid too short for the lane: raise grid_nx or lower wall_gap_m')
        lim = Settings.LIMITS
        settings = Settings(d('frequency_hz', 30.0, 'fixed-mode exciter frequency (Hz)',
                              *lim['frequency_hz']),
                            d('amplitude_mm', 1.2, 'fixed-mode nominal amplitude (mm), 0 = off',
                              *lim['amplitude_mm']),
                            d('speed_m_s', 1.0, 'fixed-mode travel speed (m/s)', *lim['speed_m_s']))
        smart = d('smart_mode', False, 'smart compactor on (true) or fixed settings (false)')
        target = d('target_degree_of_compaction', 0.94, 'target rho/rho_max under the track',
                   0.80, 0.98)
        ppv = d('wall_ppv_limit_mm_s', 40.0, 'peak particle velocity limit at the wall (mm/s)',
                1.0, 200.0)
        liftoff = d('liftoff_limit', 0.6, 'share of a window off the ground that counts as '
                    'jumping', 0.05, 1.0)
        rtf = d('real_time_factor', 1.0, 'simulated/wall time, 0 = as fast as possible', 0.0, 1000.0)
        self.rates = {'state': d('state_rate_hz', 10.0, 'compactor/state rate (sim time)', 0.5, 100.0),
                      'density': d('density_rate_hz', 2.0, 'compactor/density rate', 0.1, 50.0),
                      'accel': 1.0 / d('accel_block_s', 0.1, 'drum acceleration block length (s)',
                                       0.01, 2.0),
                      'diag': d('diagnostics_rate_hz', 1.0, '/diagnostics rate', 0.1, 10.0)}
        clock = d('publish_clock', False, 'publish /clock (simulated time)', read_only=True)
        epoch = d('epoch_s', 0.0, 'ROS time of sim time 0 (s); 0 = wall time at start',
                  0.0, 1e11, read_only=True)
        self._pause_at_s = d('pause_at_s', -1.0, 'hold the simulation at this sim time (s) '
                             'until raised; -1 = never', -1.0, 1e9)

        self.run = CompactorRun(cfg, settings, smart=False, target=target, ppv_limit_mm_s=ppv,
                                liftoff_limit=liftoff)
        # The smart mode's calibration strips take seconds of CPU. Started smart, the node
        # calibrates before it steps, so a graph released together starts together (done on
        # the loop's thread, they starved the loop: the compactor's clock fell ~20 s behind
        # the gearbox's in the demo). Otherwise they run off the loop, ready for a switch.
        if smart:
            self.get_logger().info('smart mode: calibrating the ground classes before the '
                                   'first step (a few seconds) ...')
            self.run.calibrate()
            self.run.request(smart=True)
        else:
            threading.Thread(target=self.run.calibrate, daemon=True, name='calibrate').start()

        self.pub_density = self.create_publisher(Image, 'compactor/density', 10)
        self.pub_state = self.create_publisher(Float64MultiArray, 'compactor/state', 10)
        self.pub_accel = self.create_publisher(Float64MultiArray, 'compactor/drum_acceleration', 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._due = {k: 0.0 for k in self.rates}
        self.loop = PacedLoop(self, self._step, PERIOD_S, real_time_factor=rtf, publish_clock=clock,
                              epoch_s=epoch or None, held=self._held)
        self.add_on_set_parameters_callback(self._on_params)
        self.loop.start()

    # -- parameters --------------------------------------------------------------
    def _on_params(self, params):
        ch = {}
        fixed = dict(vars(self.run.fixed))
        for p in params:
            n, v = p.name, p.value
            if n in fixed:
                fixed[n] = float(v)
        try:
            Settings(**fixed).validate()
        except ValueError as exc:
            return refuse(str(exc))
        for p in params:
            n, v = p.name, p.value
            if n in ('frequency_hz', 'amplitude_mm', 'speed_m_s'):
                ch[n] = float(v)
            elif n == 'smart_mode':
                ch['smart'] = bool(v)
            elif n == 'target_degree_of_compaction':
                ch['target'] = float(v)
            elif n == 'wall_ppv_limit_mm_s':
                ch['ppv_limit_mm_s'] = float(v)
            elif n == 'liftoff_limit':
                ch['liftoff_limit'] = float(v)
            elif n == 'real_time_factor':
                self.loop.real_time_factor = float(v)
            elif n == 'pause_at_s':
                self._pause_at_s = float(v)
                self.loop.wake()
            elif n in ('state_rate_hz', 'density_rate_hz', 'diagnostics_rate_hz'):
                self.rates[n.split('_')[0] if n != 'diagnostics_rate_hz' else 'diag'] = float(v)
            elif n == 'accel_block_s':
                self.rates['accel'] = 1.0 / float(v)
        if ch:
            self.run.request(**ch)
        return accept()

    # -- simulation loop (worker thread) ---------------------------------------
    def _held(self):
        if self.run.smart_wanted and self.run.classes is None:
            return True  # smart mode: the drum does not start before it knows its grounds
        p = self._pause_at_s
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
            level, msg, values = self.run.status()
            arr = DiagnosticArray()
            arr.header.stamp = stamp
            arr.status = [make_status('compactor_sim: compaction', 'compactor', level, msg, values)]
            self.pub_diag.publish(arr)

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

    def close(self):
        self.loop.stop()


def main(argv=None):
    return run_node(CompactorNode, 'compactor_sim', __doc__, argv)


if __name__ == '__main__':
    raise SystemExit(main())
