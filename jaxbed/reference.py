"""Published reference results the validations compare against (VALIDATION.md), as functions.

- Sangani & Acrivos (1982), Eq. 60: Stokes drag of a simple-cubic array of spheres,
  K = F/(6πμaU) = Σ_{s=0}^{30} q_s χ^s with χ = d/L (U the superficial velocity).
- Schiller & Naumann (1933): C_D = (24/Re)(1 + 0.15 Re^0.687), Re < 1000 (about ±5 % of the
  standard drag curve).
- Uhlmann & Dušek (2014): a sphere of ρ_p/ρ = 1.5 at Ga = 144 settles steadily at Re = 185.08.
- Derksen, *Settling of heavy cylindrical particles in granular beds*: the impact Reynolds numbers and
  penetration depths its text states (`DERKSEN_PUBLISHED`); the rest of its results are in its figures only.
"""

from __future__ import annotations

from typing import NamedTuple

SANGANI_ACRIVOS_Q = (
    1.000000, 1.418649, 2.012564, 2.331523, 2.564809, 2.584787, 2.873609, 3.340163, 3.536763, 3.504092,
    3.253622, 2.689757, 2.037769, 1.809341, 1.877347, 1.534685, 0.9034708, 0.2857896, -0.5512626, -1.278724,
    1.013350, 5.492491, 4.615388, -0.5736023, -2.865924, -4.709215, -6.870076, 0.1455304, 12.51891, 9.742811,
    -5.566269)
SCHILLER_NAUMANN_ACCURACY = 0.05  # relative, on C_D (VALIDATION.md)
UHLMANN_DUSEK_RE = 185.08  # Ga = 144, ρ_p/ρ = 1.5, steady vertical regime


class Published(NamedTuple):
    """What Derksen's text states for one case at d_b = 16Δ (None: not in the text; `source` says where the
    figure shows it). re_i = |u_zi| d_a/ν at first contact; depth_db = s = (z_bs − z_a∞)/d_b at rest (over the
    cylinder bed in units of the equal-volume diameter d_be = d_b); `depth_is_mean`: s is the mean of the
    paper's three realizations (release shifted by 0, ±4 d_b in x)."""

    re_i: float | None
    depth_db: float | None
    depth_is_mean: bool
    source: str


DERKSEN_PUBLISHED = {
    "base_case": Published(350.0, 1.32, True, "§4 (Re_i); §5.5 (s̄ = 1.32 d_b over three realizations); "
                                              "Ψ∞ in Figs. 4 and 6 only"),
    "friction_15_15": Published(None, None, False, "Fig. 6 only"),
    "friction_15_25": Published(None, None, False, "Fig. 6 only"),
    "friction_50_25": Published(None, None, False, "Fig. 6 only"),
    "horizontal_gamma2": Published(310.0, None, False, "Fig. 7 caption (Re_i); s in Fig. 8 only"),
    "horizontal_gamma3": Published(420.0, None, False, "Fig. 7 caption (Re_i); s in Fig. 8 only"),
    "horizontal_gamma4": Published(480.0, 3.03, True, "Fig. 7 caption (Re_i); §5.5 (s̄ = 3.03 d_b over three "
                                                      "realizations)"),
    "horizontal_gamma6": Published(None, None, False, "§5.3: 'the cylinder gets buried'; s in Fig. 8 only"),
    "lateral_8": Published(None, None, False, "Fig. 9 only"),
    "lateral_24": Published(None, None, False, "Fig. 9 only"),
    "cylinder_bed_horizontal": Published(400.0, 8.19, False, "Fig. 10 caption (Re_i); §5.5 (s = 8.19 d_be)"),
    "cylinder_bed_vertical": Published(None, 2.89, False, "§5.5 (s = 2.89 d_be)"),
    "cylinder_bed_shaken": Published(None, 2.5, False, "§5.5 (s = 2.5 d_be)"),
}
"""Derksen's stated numbers per built-in scene name. Also stated: for the horizontal γ = 4 cylinder with a single
μ = μ_bb = μ_ab, s(μ = 0.15) ≈ 5 s(μ = 0.5) (§5.3, `DERKSEN_FRICTION_RATIO`); the base case comes to rest within
t|u_zi|/d_a ≈ 100 (§4)."""
DERKSEN_FRICTION_RATIO = 5.0
DERKSEN_REST_TIME = 100.0  # t|u_zi|/d_a by which the base case is at rest, liquid included (§4)


def sangani_acrivos_k(d_over_l: float) -> float:
    """Stokes drag factor K(d/L) of a simple-cubic array (Sangani & Acrivos 1982, Eq. 60); K → 1 as d/L → 0."""
    return sum(q * d_over_l**s for s, q in enumerate(SANGANI_ACRIVOS_Q))


def settling_reynolds(galileo: float, k_periodic: float = 1.0, combine: str = "additive") -> float:
    """Terminal Re = U d/ν of a sphere at Galileo number Ga = √((ρ_p/ρ − 1) g d³)/ν, Schiller–Naumann.

    The force balance (π/6)(ρ_p − ρ) g d³ = 3πμ d U φ(Re) reads Re φ(Re) = Ga²/18 with the drag
    factor φ = F/(3πμdU). Unbounded fluid: φ = 1 + 0.15 Re^0.687. In a periodic box (simple-cubic
    array of images, Stokes factor K = `k_periodic`, e.g. `sangani_acrivos_k(d/L)`) the two corrections
    are combined either additively, φ = K + 0.15 Re^0.687 (the periodic excess of the Stokes drag added
    to the inertial one), or multiplicatively, φ = K(1 + 0.15 Re^0.687). Both are exact at Re → 0 and
    unbounded; neither is exact in between (inertia screens the images beyond the Oseen length d/Re),
    so a test should accept the band between them. Solved by bisection (φ Re is increasing).
    """
    if combine not in ("additive", "multiplicative"):
        raise ValueError(f"combine = {combine!r}; valid: 'additive', 'multiplicative'")
    if not galileo > 0 or not k_periodic >= 1.0:
        raise ValueError(f"galileo = {galileo!r} must be > 0 and k_periodic = {k_periodic!r} ≥ 1")

    def phi(re):
        inertial = 0.15 * re**0.687
        return k_periodic + inertial if combine == "additive" else k_periodic * (1.0 + inertial)

    target = galileo**2 / 18.0
    lo, hi = 0.0, target  # φ ≥ 1, so Re ≤ Ga²/18
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * phi(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)

