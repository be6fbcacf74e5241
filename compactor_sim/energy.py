"""Energy audit of a compaction run: where the work of the exciter and of gravity went.

Per pass of the drum (``Simulation(audit=True)``, ``Simulation.energy_audit``): the
work put in (exciter and gravity on the drum, and the drive that rolls it on against
the rolling resistance of its rut) against what the ground dissipated (its
dampers, mass-proportional damping and absorbing boundaries, the shear links' slip, the
change of the cells' rest shape by compaction, flow and crushing, and the stiffness
updates), the change of the elastic energy the ground stores and of the kinetic energy
of drum and ground. Each term is summed step by step in the compiled loop
(kernel._audit_ground), not taken as a difference, so the residual measures what the
model gets wrong: energy the crushing law or the contact made or lost.
"""
from dataclasses import dataclass

import numpy as np

from cm_base.arrays import FloatArray
from compactor_sim import kernel
from compactor_sim.drum import Drum
from compactor_sim.soil import SoilGrid


@dataclass(frozen=True)
class PassEnergy:
    """Energy balance of one pass (J).

    ``residual_j`` = work in + the scheme's terms − (dissipated + change of stored +
    change of kinetic); ``closure`` is its share of the work put in.
    """

    pass_index: int
    exciter_j: float
    gravity_j: float
    # the drive against the rolling resistance: what the contact gave the ground beyond
    # the drum's work on it (the contact skin stores a few joules)
    drive_j: float
    dampers_j: float
    absorbed_j: float           # mass-proportional damping and absorbing boundaries
    slip_j: float               # shear links past their Mohr-Coulomb limit
    rest_shape_j: float         # compaction, plastic flow and crushing (with the contact's
                                # work on the top cells' settlement by it)
    stiffness_j: float          # links re-derived at a new density under the same forces
    # the explicit step's O(dt²) terms (kernel._audit_ground): what symplectic Euler adds
    # beyond the work of the forces (it averages out over a cycle of a free oscillation,
    # not under impacts and damping)
    scheme_j: float
    elastic_change_j: float     # of the ground
    kinetic_change_j: float     # of drum and ground
    elastic_j: float            # stored in the ground at the end of the pass
    kinetic_j: float            # of drum and ground at the end of the pass

    @property
    def work_in_j(self) -> float:
        """Work put in (J): exciter, gravity and drive."""
        return self.exciter_j + self.gravity_j + self.drive_j

    @property
    def dissipated_j(self) -> float:
        """Energy dissipated (J): dampers, absorption, slip, rest shape and stiffness."""
        return (self.dampers_j + self.absorbed_j + self.slip_j + self.rest_shape_j
                + self.stiffness_j)

    @property
    def residual_j(self) -> float:
        """What the balance leaves unexplained (J)."""
        return self.work_in_j + self.scheme_j - (self.dissipated_j + self.elastic_change_j
                                                 + self.kinetic_change_j)

    @property
    def closure(self) -> float:
        """|residual| / |work in| (dimensionless)."""
        return abs(self.residual_j) / max(abs(self.work_in_j), 1e-30)


class EnergyAudit:
    """Accumulators of a SoilGrid's compiled loop and the per-pass balance made from them.

    The accumulators are ``grid.audit``, one per kernel.AUDIT name.
    """

    def __init__(self, grid: SoilGrid, drum: Drum) -> None:
        self.grid, self.drum = grid, drum
        grid.audit = np.zeros(len(kernel.AUDIT))
        self.passes: list[PassEnergy] = []
        self._last = self._snapshot()

    def _snapshot(self) -> tuple[FloatArray, float, float]:
        g = self.grid
        m = np.tile(g.mass_kg.ravel(), 2)
        v = np.asarray(g.V, dtype=float)
        kinetic = 0.5 * float(np.dot(m, v * v)) + 0.5 * self.drum._m * self.drum.v_m_s ** 2
        elastic = float(kernel.elastic_energy_j(g.Th, g.Tv, g.P, g.Kh, g.Kv, g.lam_q,
                                                g.dx_m * g.dz_m * g.width_m))
        return g.audit.copy(), elastic, kinetic

    def close_pass(self, pass_index: int) -> PassEnergy:
        """Return the balance since the last call (or the start), appended to ``passes``."""
        (a0, e0, k0), now = self._last, self._snapshot()
        self._last = now
        a = dict(zip(kernel.AUDIT, now[0] - a0))
        row = PassEnergy(pass_index=int(pass_index), exciter_j=a['exciter'],
                         gravity_j=a['gravity'],
                         drive_j=a['ground_contact'] + a['surface'] - a['drum_contact'],
                         dampers_j=a['dampers'], absorbed_j=a['absorbed'], slip_j=a['slip'],
                         rest_shape_j=a['rest_shape'] + a['surface'],
                         stiffness_j=a['stiffness'], scheme_j=a['scheme'],
                         elastic_change_j=now[1] - e0, kinetic_change_j=now[2] - k0,
                         elastic_j=now[1], kinetic_j=now[2])
        self.passes.append(row)
        return row
