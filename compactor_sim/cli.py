"""``cm_sim compactor``: smart compactor against fixed settings, offline, as a table."""
import time

from cm_base.errors import CliError
from compactor_sim.controller import FixedController, SmartController
from compactor_sim.drum import Settings
from compactor_sim.runtime import site_classes
from compactor_sim.scene import (Simulation, meets_target,
                                 wall_scene)

DEFAULT_FIXED = ['30,1.2,1.0', '30,0.6,1.0', '50,0.5,1.0', '40,0.8,0.6']


def register(subparsers):
    p = subparsers.add_parser(
        'compactor', help='compare the smart compactor with fixed settings (offline)',
        description='Runs the compactor model on heterogeneous ground (a soft zone, then fill '
                    'towards a wall) with the smart controller and with each fixed setting, and '
                    'prints passes, energy, degree of compaction and peak wall PPV.')
    p.add_argument('--target', type=float, default=0.94,
                   help='target degree of compaction rho/rho_max (default 0.94)')
    p.add_argument('--ppv-limit', type=float, default=40.0, help='wall PPV limit, mm/s (40)')
    p.add_argument('--passes', type=int, default=8, help='pass budget (8)')
    p.add_argument('--fixed', action='append', metavar='F,A,V',
                   help='fixed setting: frequency Hz, amplitude mm, speed m/s (repeatable; '
                        'default: ' + ' '.join(DEFAULT_FIXED) + ')')
    p.add_argument('--nx', type=int, default=60, help='cells along travel, 0.2 m each (60)')
    p.add_argument('--nz', type=int, default=12, help='cells in depth, 0.1 m each (12)')
    p.set_defaults(func=run)


def _parse_fixed(text):
    try:
        f, a, v = (float(x) for x in text.split(','))
        return Settings(f, a, v).validate()
    except ValueError as exc:
        raise CliError(f'--fixed {text!r}: expected F,A,V within the machine ranges ({exc})')


def run(args):
    if not 0.8 <= args.target <= 0.98:
        raise CliError('--target must be within 0.80-0.98')
    if args.passes < 1 or args.ppv_limit <= 0:
        raise CliError('--passes must be >= 1 and --ppv-limit > 0')
    if args.nx < 30 or args.nz < 6:
        raise CliError('--nx must be >= 30 and --nz >= 6')
    fixed = [_parse_fixed(t) for t in (args.fixed or DEFAULT_FIXED)]
    scene = wall_scene(nx=args.nx, nz=args.nz)
    t0 = time.perf_counter()
    classes = site_classes()
    rows = []
    smart = SmartController(scene.lane(), classes, args.target, ppv_limit_mm_s=args.ppv_limit,
                            wall_x_m=scene.wall_x_m(), max_passes=args.passes)
    rows.append(('smart', Simulation(scene, controller=smart).run(max_passes=args.passes)))
    for st in fixed:
        sim = Simulation(scene, controller=FixedController(st))
        rows.append((f'fixed {st.frequency_hz:g} Hz {st.amplitude_mm:g} mm {st.speed_m_s:g} m/s',
                     sim.run(max_passes=args.passes)))
    print(f'ground: soft zone 0-4.5 m, fill to a wall at {scene.wall_x_m():.1f} m; target '
          f'{args.target:.3f} (mean, and p10 >= target - 0.015); wall limit {args.ppv_limit:g} mm/s')
    print(f'{"run":<30} {"passes":>6} {"energy kJ":>10} {"DoC mean":>9} {"DoC p10":>8} '
          f'{"PPV mm/s":>9}  result')
    for name, r in rows:
        reached = meets_target(r, args.target)
        within = r['wall_ppv_peak_mm_s'] < args.ppv_limit
        verdict = ('target reached' if reached else 'target missed') + ', ' + \
            ('wall safe' if within else 'WALL LIMIT BROKEN')
        print(f'{name:<30} {r["passes"]:>6d} {r["energy_kj"]:>10.1f} {r["doc_mean"]:>9.3f} '
              f'{r["doc_p10"]:>8.3f} {r["wall_ppv_peak_mm_s"]:>9.1f}  {verdict}')
    print(f'smart controller: {smart.status}; {time.perf_counter() - t0:.1f} s wall time')
    return 0
