"""Units inside the solver: millimetre, second, pascal.

dolfinx's geometric searches use absolute tolerances (about 1e-6 in the mesh's
unit), so with H = 10 um the mesh cannot be in metres. In mm, with stresses in
Pa, the viscous stress mu grad(u) is in Pa for mu in Pa s and u in mm/s, and
elastic stress is in Pa for E in Pa and u in mm; only density needs a factor:
rho (kg/m^3) u.grad(u) (mm/s^2) = 1e-6 rho Pa/mm.
"""
MM = 1e-3  # metres per solver length unit
RHO_FACTOR = 1e-6  # kg/m^3 -> Pa s^2 / mm^2


def length(m: float) -> float:
    """metres -> mm"""
    return m / MM


def flow_per_width(q_m2_s: float) -> float:
    """flow rate per unit width, m^2/s -> mm^2/s"""
    return q_m2_s / MM**2


def density(rho_si: float) -> float:
    return rho_si * RHO_FACTOR
