"""Dimensional systems and the dimensionless groups of the reduced model.

Notation follows Karan et al., Phys. Rev. E 104, 015108 (2021), Table III:

* gamma = H / L, aspect ratio of the channel;
* beta = max(Delta) / L, layer thickness ratio;
* kappa = x_c / L, axial length scale (x runs over [-1/kappa, 1/kappa]);
* phi0 = (beta kappa / gamma^3) mu Q / ((lambda + 2 G) L^2), deflection scale;
* p0_bar = (gamma^3 / kappa) p0* L^2 / (mu Q), dimensionless outlet pressure.

The pressure scale is (kappa / gamma^3) mu Q / L^2 (Pa) and the deflection
scale phi0 L (m). Lengths are in metres, moduli and pressures in pascal,
viscosity in Pa s, density in kg/m^3 and Q is a flow rate per unit width (m^2/s).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from . import _validate as v

__all__ = ["System", "Dimensionless", "TABLE1", "TABLE2", "system", "lame"]


def lame(E: float, nu: float) -> tuple[float, float]:
    """Lame parameters (lambda, G) in Pa from Young's modulus E (Pa) and Poisson's ratio nu."""
    E = v.positive("E", E, unit="Pa")
    nu = v.in_range("nu", nu, 0.0, 0.5, hi_open=True)
    G = E / (2.0 * (1.0 + nu))
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    return lam, G


@dataclass(frozen=True)
class System:
    """A dimensional channel-and-layer system (SI units).

    Parameters
    ----------
    L : half length of the channel (m); x* runs over [-L, L].
    H : undeformed channel height (m).
    Delta_max : maximum undeformed layer thickness (m).
    E : Young's modulus of the layer (Pa).
    nu : Poisson's ratio of the layer, in [0, 0.5).
    mu : dynamic viscosity (Pa s).
    rho : density (kg/m^3); enters only the reduced Reynolds number.
    Q : flow rate per unit width (m^2/s).
    kappa : axial length scale x_c / L (dimensionless).
    p0 : outlet pressure p0* (Pa), or None when the case fixes p0_bar instead.
    """

    L: float
    H: float
    Delta_max: float
    E: float
    nu: float
    mu: float
    rho: float
    Q: float
    kappa: float = 0.2
    p0: float | None = None

    def __post_init__(self):
        for name, unit in (("L", "m"), ("H", "m"), ("Delta_max", "m"), ("mu", "Pa s"),
                           ("rho", "kg/m^3"), ("Q", "m^2/s"), ("kappa", "")):
            v.positive(name, getattr(self, name), unit=unit)
        lame(self.E, self.nu)
        if self.H >= self.L:
            raise ValueError(f"H must be < L for a slender channel; got H = {self.H!r} m, L = {self.L!r} m")
        if self.p0 is not None:
            v.finite("p0", self.p0)

    @classmethod
    def from_lame(cls, *, lam: float, G: float, **fields) -> "System":
        """A system given the Lame parameters lambda >= 0 and G > 0 (Pa) instead of E and nu."""
        lam = v.nonnegative("lam", lam, unit="Pa")
        G = v.positive("G", G, unit="Pa")
        E = G * (3 * lam + 2 * G) / (lam + G)
        nu = lam / (2 * (lam + G))
        return cls(E=E, nu=nu, **fields)

    @property
    def lam(self) -> float:
        """First Lame parameter lambda (Pa)."""
        return lame(self.E, self.nu)[0]

    @property
    def G(self) -> float:
        """Shear modulus G (Pa)."""
        return lame(self.E, self.nu)[1]

    @property
    def M(self) -> float:
        """Confined (P-wave) modulus lambda + 2 G (Pa)."""
        lam, G = lame(self.E, self.nu)
        return lam + 2.0 * G

    @property
    def pressure_scale(self) -> float:
        """(kappa / gamma^3) mu Q / L^2 (Pa)."""
        gamma = self.H / self.L
        return self.kappa / gamma**3 * self.mu * self.Q / self.L**2

    @property
    def reynolds(self) -> float:
        """Reduced (lubrication) Reynolds number (gamma / kappa) rho Q / mu."""
        return (self.H / self.L) / self.kappa * self.rho * self.Q / self.mu

    def with_(self, **changes) -> "System":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def dimensionless(self) -> "Dimensionless":
        """The dimensionless groups of this system."""
        gamma = self.H / self.L
        beta = self.Delta_max / self.L
        phi0 = beta * self.kappa / gamma**3 * self.mu * self.Q / (self.M * self.L**2)
        p0_bar = None if self.p0 is None else self.p0 / self.pressure_scale
        return Dimensionless(gamma=gamma, kappa=self.kappa, beta=beta, phi0=phi0, p0_bar=p0_bar)


@dataclass(frozen=True)
class Dimensionless:
    """Dimensionless groups gamma, kappa, beta, phi0 and (optionally) p0_bar."""

    gamma: float
    kappa: float
    beta: float
    phi0: float
    p0_bar: float | None = None

    def __post_init__(self):
        for name in ("gamma", "kappa", "beta", "phi0"):
            v.positive(name, getattr(self, name))
        if self.p0_bar is not None:
            v.finite("p0_bar", self.p0_bar)

    @property
    def a(self) -> float:
        """phi0 / gamma: gap = 1 + a xi p."""
        return self.phi0 / self.gamma

    def rescaled(self, factor: float) -> "Dimensionless":
        """beta and phi0 multiplied by ``factor`` (inverse-B regularisation)."""
        factor = v.positive("factor", factor)
        return replace(self, beta=self.beta * factor, phi0=self.phi0 * factor)


# Table I of the paper (first representative system), with the starting layer
# thickness of 1 mm (beta = 0.02) used before inverse-B rescaling, kappa = 0.2.
TABLE1 = System(L=0.05, H=10e-6, Delta_max=1e-3, E=9.5e3, nu=0.46, mu=1e-3, rho=1e3,
                Q=6.25e-10, kappa=0.2)
# Table II: nearly incompressible layer.
TABLE2 = System(L=0.05, H=10e-6, Delta_max=1e-3, E=9.695e3, nu=0.49, mu=1e-3, rho=1e3,
                Q=3.7 * 6.25e-10, kappa=0.2)

_SYSTEMS = {"table1": TABLE1, "table2": TABLE2}


def system(name: str) -> System:
    """The paper's representative system by name: 'table1' or 'table2'."""
    try:
        return _SYSTEMS[name]
    except KeyError:
        raise ValueError(f"system must be one of {sorted(_SYSTEMS)}; got {name!r}") from None
