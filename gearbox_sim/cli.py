"""``cm_sim modes``: eigenvalues and natural frequencies of the gearbox model (eqs 15-16, 22-23)."""
import json

from cm_base.errors import CliError
from gearbox_sim.model import RADII, GearboxParams, dof_names, modal_analysis


def register(subparsers):
    p = subparsers.add_parser(
        'modes', help='eigenvalues and natural frequencies of the planetary gearbox model',
        description='Modal analysis of the torsional planetary-gearbox model (paper eqs 15-16). '
                    'Defaults are the paper\'s Table 1 and give its eqs 22-23; '
                    '--stiffness-factor 0.8 gives Table 2 (cracked).')
    p.add_argument('--planets', type=int, default=GearboxParams.n_planets, metavar='N',
                   help='number of planets N >= 2 (default %(default)s)')
    p.add_argument('--stiffness-factor', type=float, default=1.0, metavar='F',
                   help='uniform mesh stiffness factor, > 0 (default %(default)s; 0.8 = Table 2 crack)')
    p.add_argument('--radii', choices=RADII, default=GearboxParams.radii,
                   help="mesh lever arms: 'paper' (eq 14 as printed, default) or 'base' "
                        "(base radii, Lin & Parker)")
    p.add_argument('--json', action='store_true', help='print JSON instead of a table')
    p.set_defaults(func=run_modes)


def modes_report(n_planets=3, stiffness_factor=1.0, radii='paper'):
    """Dict with eigenvalues (rad²/s²), ω0 (rad/s), f (Hz), γ (1/s) and mode shapes; ValueError on bad input."""
    params = GearboxParams(n_planets=n_planets, radii=radii).validate()
    if not stiffness_factor > 0 or stiffness_factor == float('inf'):
        raise ValueError(f'stiffness factor must be a positive finite number, got {stiffness_factor}')
    m = modal_analysis(params, stiffness_factor)
    return {
        'n_planets': n_planets,
        'stiffness_factor': stiffness_factor,
        'radii': radii,
        'eigenvalues': m.eigenvalues.tolist(),
        'omega0_rad_s': m.omega0_rad_s.tolist(),
        'freq_hz': m.freq_hz.tolist(),
        'damping_per_s': m.damping_per_s.tolist(),
        'rigid': m.rigid.tolist(),
        'bodies': dof_names(n_planets),
        'shapes': m.shapes.T.tolist(),  # one list per mode, mass-normalised
    }


def run_modes(args):
    try:
        rep = modes_report(args.planets, args.stiffness_factor, args.radii)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    print(f"planetary gearbox, N = {rep['n_planets']} planets, mesh stiffness factor "
          f"{rep['stiffness_factor']:g}, {rep['radii']} radii")
    print('eigenvalues (x1e6 rad^2/s^2): '
          + ', '.join(f'{v / 1e6:.4f}' for v in rep['eigenvalues']))
    print(f"{'mode':>4}  {'eigenvalue':>12}  {'omega0 rad/s':>12}  {'f Hz':>9}  kind")
    for i, (lam, w, f, rigid) in enumerate(zip(rep['eigenvalues'], rep['omega0_rad_s'],
                                               rep['freq_hz'], rep['rigid'])):
        kind = 'rigid body (shaft rotation)' if rigid else 'vibration'
        print(f'{i:>4}  {lam:>12.6g}  {w:>12.2f}  {f:>9.3f}  {kind}')
    return 0
