"""Fuzzy part of the full-frequency harmonic controller (FFHC), Cui et al. 2025, Sec. 4.1.2.

The fuzzy controller maps the harmonic-current error ``E`` [A] and its rate ``E_c`` [A/s] to a
harmonic compensation voltage ``U`` [V]:

* quantisation / scaling (eq. 28): ``K_e = F/E``, ``K_ec = F/E_c``, ``K_u = U/F`` with the
  normalised universe ``[-F, F] = [-3, 3]`` and the paper's basic universes ``E = 15 A``,
  ``E_c = 2000 A/s``, ``U = 10 V``;
* seven linguistic terms NL NM NS ZO PS PM PL (indices 0..6), triangular membership functions
  centred at -3..3 with half-width 1 (so the memberships of any input sum to 1). Inputs are
  clipped to the universe edge, so anything beyond ``+-E`` is fully PL / NL;
* Mamdani max-min inference: rule (i, j) fires with ``min(mu_E_i, mu_Ec_j)``, each output term
  takes the max over the rules that produce it;
* weighted-average defuzzification (eq. 29): ``u = sum_k c_k w_k / sum_k w_k`` with ``c_k`` the
  output term centres and ``w_k`` the aggregated term heights (the usual reading of eq. 29).

Rule table (Table 9) -- which PS row we use
-------------------------------------------
Writing term indices ``t in 0..6`` for NL..PL, every row of the printed Table 9 except PS obeys
the antisymmetry ``R[6-i][6-j] = 6 - R[i][j]`` (negating both inputs negates the output). The
printed PS row ``ZO NS NM NM NL NL NL`` instead repeats the PL row. Mirroring the NS row
``PL PM PS ZO ZO NS NM`` gives ``PM PS ZO ZO NS NM NL``, and that is the row used in
:data:`RULES`. The printed row breaks the table's own symmetry: along ``E_c = 0`` it makes the
response jump from ZO (at E = ZO) straight to NM (at E = PS), while for negative errors the NS row
stays at ZO. So small positive errors get twice the local slope that small negative errors get,
the output saturates at NM from E = PS on, and the controller acts differently on the two halves
of a symmetric harmonic. (With triangular memberships the output is still a continuous function,
but it has a steep step between ZO and PS that only exists on one side of zero.) We read the
printed row as a typesetting slip. :data:`RULES_PRINTED` keeps the printed table for comparison.

Sign convention
---------------
The paper defines ``E = i_hat* - i_hat = -i_hat`` (target 0). Table 9 maps ``E = PL`` to negative
output and ``E = NL`` to positive output: ``U`` *decreases* with ``E``. In the d-q plant a
positive voltage raises the current. If ``U`` were added to the voltage reference with the
paper's ``E``, a current below target (``E > 0``) would get a negative voltage and be pushed further
down. That is positive feedback, and the paper's own wording ("E and E_c both NL ... U is PL") says
the same thing. Table 9 is therefore written for ``E = i_hat - i_hat*``, or for an injection that
is *subtracted*. :func:`fuzzy_output` implements Table 9 literally. :func:`fuzzy_compensation`
takes the observed harmonic current, forms the paper's ``E = -i_hat``, ``E_c = -d(i_hat)/dt``,
and multiplies the table output by :data:`FUZZY_SIGN` ``= -1``. The result is a voltage that
opposes the harmonic current (``i_hat > 0`` gives ``U < 0``) and can be *added* to the
current-loop output. With the antisymmetric :data:`RULES` this equals
``fuzzy_output(i_hat, d(i_hat)/dt)``.

The inference kernels are hand-written numba ``@njit(cache=True)`` functions (no scikit-fuzzy or
similar) because they run every control sample inside the numba-compiled simulation loop.
:func:`mamdani_reference` is an independent, slow, plain-Python textbook implementation that is
only used as a test oracle.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "EC_MAX",
    "E_MAX",
    "F_NORM",
    "FUZZY_SIGN",
    "HALF_WIDTH",
    "N_TERMS",
    "RULES",
    "RULES_PRINTED",
    "TERM_NAMES",
    "U_MAX",
    "fuzzy_compensation",
    "fuzzy_output",
    "mamdani_reference",
]

#: Linguistic terms, index 0..6.
TERM_NAMES: tuple[str, ...] = ("NL", "NM", "NS", "ZO", "PS", "PM", "PL")
N_TERMS = 7
#: Half-range of the normalised universe [-F, F] (F_e = F_ec = F_u = 3), eq. 28.
F_NORM = 3.0
#: Half-width of every triangular membership function on the normalised universe.
HALF_WIDTH = 1.0
#: Basic universes of the paper (Sec. 4.1.2): E [A], E_c [A/s], U [V].
E_MAX = 15.0
EC_MAX = 2000.0
U_MAX = 10.0
#: Multiplies the Table-9 output so that the compensation is negative feedback (module docstring).
FUZZY_SIGN = -1.0


def _rows(*rows: str) -> np.ndarray:
    idx = {name: k for k, name in enumerate(TERM_NAMES)}
    return np.array([[idx[t] for t in row.split()] for row in rows], dtype=np.int64)


#: Table 9 exactly as printed (rows E = NL..PL, columns E_c = NL..PL, values term indices).
RULES_PRINTED: np.ndarray = _rows(
    "PL PL PL PM PM PS ZO",  # E = NL
    "PL PL PM PM PS ZO NS",  # E = NM
    "PL PM PS ZO ZO NS NM",  # E = NS
    "PM PM PS ZO NS NM NM",  # E = ZO
    "ZO NS NM NM NL NL NL",  # E = PS  (as printed: a copy of the PL row)
    "PS ZO NS NM NM NL NL",  # E = PM
    "ZO NS NM NM NL NL NL",  # E = PL
)
RULES_PRINTED.setflags(write=False)

#: Table 9 with the PS row restored by antisymmetry from the NS row (the table used).
RULES: np.ndarray = RULES_PRINTED.copy()
RULES[4] = (N_TERMS - 1) - RULES_PRINTED[2, ::-1]  # PM PS ZO ZO NS NM NL
RULES.setflags(write=False)


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True)
def fuzzy_output(
    e: float, ec: float, e_max: float, ec_max: float, u_max: float, rules: np.ndarray
) -> float:
    """Table-9 fuzzy controller: Mamdani max-min, weighted-average defuzzification.

    Implements eq. 28 (quantisation/scale factors) and eq. 29 (defuzzification) literally, with
    no feedback-sign correction. Use :func:`fuzzy_compensation` for the voltage to inject.

    Args:
        e: Error E [A], in the sign convention of ``rules`` (Table 9 falls with E).
        ec: Error rate E_c [A/s].
        e_max: Basic universe of E, ``[-e_max, e_max]`` [A] (paper: 15 A).
        ec_max: Basic universe of E_c [A/s] (paper: 2000 A/s).
        u_max: Basic universe of the output [V] (paper: 10 V).
        rules: (7, 7) int array, rows E, columns E_c, values output term index 0..6
            (:data:`RULES` or :data:`RULES_PRINTED`).

    Returns:
        The defuzzified output U [V], in ``[-u_max, u_max]``. Returns 0 if no rule fires,
        which cannot happen with the full-coverage triangles but is guarded anyway.
    """
    k_e = F_NORM / e_max  # eq. 28
    k_ec = F_NORM / ec_max
    k_u = u_max / F_NORM
    x = _clip(k_e * e, -F_NORM, F_NORM)
    y = _clip(k_ec * ec, -F_NORM, F_NORM)
    w = np.zeros(N_TERMS)
    for i in range(N_TERMS):
        mu_e = 1.0 - abs(x - (i - 3.0)) / HALF_WIDTH
        if mu_e <= 0.0:
            continue
        for j in range(N_TERMS):
            mu_ec = 1.0 - abs(y - (j - 3.0)) / HALF_WIDTH
            if mu_ec <= 0.0:
                continue
            s = min(mu_e, mu_ec)  # Mamdani "and" = min
            k = rules[i, j]
            if s > w[k]:  # aggregation = max
                w[k] = s
    num = 0.0
    den = 0.0
    for k in range(N_TERMS):
        num += (k - 3.0) * w[k]
        den += w[k]
    if den <= 0.0:
        return 0.0
    return k_u * (num / den)  # eq. 29, scaled back by K_u


@njit(cache=True)
def fuzzy_compensation(
    i_hat: float,
    di_hat_dt: float,
    e_max: float,
    ec_max: float,
    u_max: float,
    rules: np.ndarray,
) -> float:
    """Fuzzy harmonic compensation voltage with the negative-feedback sign.

    Forms the paper's error ``E = i_hat* - i_hat = -i_hat`` and rate ``E_c = -d(i_hat)/dt``
    (Sec. 4.1.2, target ``i_hat* = 0``), evaluates Table 9 (:func:`fuzzy_output`) and applies
    :data:`FUZZY_SIGN`. The result opposes the harmonic current (``i_hat > 0`` gives a
    negative voltage) and is meant to be *added* to the current-loop voltage.

    Args:
        i_hat: Observed harmonic current on one axis [A] (eq. 27).
        di_hat_dt: Its time derivative [A/s].
        e_max: Basic universe of E [A].
        ec_max: Basic universe of E_c [A/s].
        u_max: Basic universe of the output [V].
        rules: (7, 7) rule table, see :func:`fuzzy_output`.

    Returns:
        Compensation voltage [V] in ``[-u_max, u_max]``.
    """
    return FUZZY_SIGN * fuzzy_output(-i_hat, -di_hat_dt, e_max, ec_max, u_max, rules)


def _tri(x: np.ndarray | float, centre: float, half_width: float) -> np.ndarray:
    return np.maximum(0.0, 1.0 - np.abs(np.asarray(x, dtype=float) - centre) / half_width)


def mamdani_reference(
    e: float,
    ec: float,
    e_max: float = E_MAX,
    ec_max: float = EC_MAX,
    u_max: float = U_MAX,
    rules: np.ndarray = RULES,
    n_grid: int = 6001,
    method: str = "weighted",
) -> float:
    """Slow textbook Mamdani controller, used only as a test oracle for :func:`fuzzy_output`.

    Written independently of the numba kernel: named terms, a rule dictionary, output membership
    functions sampled on a discretised output universe, each clipped at its rule's firing
    strength (min) and aggregated with max. ``method="weighted"`` defuzzifies with eq. 29 over the
    term centres, reading the aggregated membership at the centres. ``method="centroid"`` gives
    the discretised centre of gravity of the aggregated set. It is only for comparison and is
    *not* what the paper's eq. 29 describes.

    Args:
        e: Error E [A].
        ec: Error rate E_c [A/s].
        e_max: Basic universe of E [A].
        ec_max: Basic universe of E_c [A/s].
        u_max: Basic universe of U [V].
        rules: (7, 7) rule table, rows E, columns E_c, values term indices.
        n_grid: Number of points of the normalised output universe ``[-3, 3]``. It must satisfy
            ``(n_grid - 1) % 6 == 0`` so that the term centres are grid points.
        method: ``"weighted"`` (eq. 29) or ``"centroid"``.

    Returns:
        Defuzzified output voltage [V].
    """
    if (n_grid - 1) % 6:
        raise ValueError("n_grid - 1 must be a multiple of 6 so the term centres are on the grid")
    centres = {name: float(k - 3) for k, name in enumerate(TERM_NAMES)}
    rule_base = {
        (TERM_NAMES[i], TERM_NAMES[j]): TERM_NAMES[int(rules[i][j])]
        for i in range(N_TERMS)
        for j in range(N_TERMS)
    }
    f = F_NORM
    x = min(max(e * (f / e_max), -f), f)  # quantisation K_e, saturating at the edges
    y = min(max(ec * (f / ec_max), -f), f)
    mu_e = {name: float(_tri(x, c, HALF_WIDTH)) for name, c in centres.items()}
    mu_ec = {name: float(_tri(y, c, HALF_WIDTH)) for name, c in centres.items()}

    steps = (n_grid - 1) // 2
    grid = (np.arange(n_grid) - steps) / (steps / f)  # term centres are exact integers
    aggregate = np.zeros(n_grid)
    for (term_e, term_ec), term_u in rule_base.items():
        strength = min(mu_e[term_e], mu_ec[term_ec])
        if strength <= 0.0:
            continue
        clipped = np.minimum(strength, _tri(grid, centres[term_u], HALF_WIDTH))
        aggregate = np.maximum(aggregate, clipped)

    if method == "weighted":
        num = den = 0.0
        for c in centres.values():
            height = float(aggregate[int(np.argmin(np.abs(grid - c)))])
            num += c * height
            den += height
    elif method == "centroid":
        num = float(np.sum(grid * aggregate))
        den = float(np.sum(aggregate))
    else:
        raise ValueError(f"unknown method {method!r}")
    if den <= 0.0:
        return 0.0
    return (u_max / f) * num / den
