"""Physics oracles: closed-form cases, static equilibrium, solve_ivp, convergence order,
energy-consistent coupling, and the paper's Condition 1 / 2 figures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ieds_gym.analysis import metrics
from ieds_gym.analysis.metrics import peak_frequency
from ieds_gym.analysis.simulate import run_scenario
from ieds_gym.physics import layout as L
from ieds_gym.physics.control import control_update
from ieds_gym.physics.integrate import WORK_SHAPE, rhs, rk4_period, run_lane
from ieds_gym.physics.linear import linearized_mechanics
from ieds_gym.physics.motor import clarke, inv_clarke, inv_park, park, torque
from ieds_gym.physics.params import IEDSParams, ParameterError, paper_preset
from ieds_gym.physics.simulator import Simulator
from ieds_gym.tasks.scenarios import condition1, condition2_differential


@pytest.fixture(scope="module")
def cond1():
    return run_scenario(condition1(duration=1.5))


# ---------------------------------------------------------------- closed forms ----------
def test_park_clarke_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(100):
        d, q, th = rng.normal(size=3) * [50, 50, 10]
        s, c = math.sin(th), math.cos(th)
        a, b = inv_park(d, q, s, c)
        ia, ib, ic = inv_clarke(a, b)
        assert ia + ib + ic == pytest.approx(0.0, abs=1e-12)
        a2, b2 = clarke(ia, ib, ic)
        d2, q2 = park(a2, b2, s, c)
        assert (d2, q2) == pytest.approx((d, q), abs=1e-12)
    # amplitude invariance: a balanced set of amplitude 7 maps to |dq| = 7
    th = 0.3
    ia, ib, ic = (7 * math.cos(th), 7 * math.cos(th - 2 * math.pi / 3),
                  7 * math.cos(th + 2 * math.pi / 3))
    d, q = park(*clarke(ia, ib, ic), math.sin(th), math.cos(th))
    assert (d, q) == pytest.approx((7.0, 0.0), abs=1e-12)


def test_rl_circuit_step_response_closed_form():
    """Locked rotor at theta = 0, d-axis voltage step: i_d = U/R (1 - exp(-t R / L_d)) (an
    ideal inverter: no dead time, no device drop)."""
    P = IEDSParams().with_overrides({"inverter.dead_time": 0.0, "inverter.device_drop": 0.0})
    p, ip = P.lower(10e-6)
    x = np.zeros(L.N_STATE)
    work = np.zeros(WORK_SHAPE)
    aux0 = np.zeros(L.N_AUX)
    U = 0.5
    ext = np.zeros(L.N_EXT)
    t_end = 0.02
    n_periods = int(round(t_end / 1e-4))
    for _ in range(n_periods):
        rk4_period(x, U, 0.0, ext, p, ip, 10, 10e-6, work, aux0)
    R, Ld = P.motor.R_s, P.motor.L_d
    expected = U / R * (1 - math.exp(-t_end * R / Ld))
    assert x[L.X_ID] == pytest.approx(expected, rel=1e-9)
    assert x[L.X_IQ] == pytest.approx(0.0, abs=1e-9)  # no speed, no cross-coupling
    assert abs(x[L.X_OM0]) < 1e-9  # no q current: no torque (reluctance term needs i_q)


def test_torque_equation_6():
    P = IEDSParams()
    p, ip = P.lower(10e-6)
    m = P.motor
    for i_d, i_q in [(0.0, 59.5), (-20.0, 100.0), (10.0, -30.0)]:
        exp = 1.5 * m.pole_pairs * ((m.L_d - m.L_q) * i_d * i_q + m.psi_f * i_q)
        assert torque(i_d, i_q, p, ip) == pytest.approx(exp, rel=1e-14)
    assert m.K_t == pytest.approx(0.168)
    assert 10.0 / m.K_t == pytest.approx(59.52, rel=1e-3)


def test_gear_geometry_matches_table5():
    P = IEDSParams()
    assert math.degrees(P.stage1.beta_b) == pytest.approx(22.935, abs=0.01)
    assert math.degrees(P.stage2.beta_b) == pytest.approx(20.141, abs=0.01)
    assert P.ratio == pytest.approx(45 / 19 * 75 / 26)


def test_static_equilibrium_torque_flow():
    """Speeds follow the ratio chain, mesh forces carry T / (R_b cos b_b), the body load is
    T x ratio, and every acceleration vanishes at the equilibrium (static torque balance)."""
    P = paper_preset().with_overrides({"stage1.stiffness_ratio": 0.0,
                                       "stage2.stiffness_ratio": 0.0,
                                       "stage1.te_amplitude": 0.0, "stage2.te_amplitude": 0.0})
    sim = Simulator(P)
    sim.reset(1000.0, 10.0)
    x = sim.x
    w = x[L.X_OM0:L.X_OM0 + 8]
    assert w[2] == pytest.approx(w[0] * 19 / 45, rel=1e-12)
    assert w[4] == pytest.approx(w[0] * 19 / 45 * 26 / 75, rel=1e-12)
    assert -sim.base_ext[7] == pytest.approx(10 * 45 / 19 * 75 / 26, rel=1e-12)
    assert -sim.base_ext[7] == pytest.approx(68.3, abs=0.05)
    dx = np.zeros(L.N_STATE)
    aux = np.zeros(L.N_AUX)
    rhs(x, 0.0, 0.0, sim.base_ext, sim.p, sim.ip, dx, aux)
    f1 = 10.0 / (P.stage1.r_bp * math.cos(P.stage1.beta_b))
    f2 = 10.0 * 45 / 19 / (P.stage2.r_bp * math.cos(P.stage2.beta_b))
    assert aux[L.A_FM1] == pytest.approx(f1, rel=1e-9)
    assert aux[L.A_FM2] == pytest.approx(f2, rel=1e-9)
    assert aux[L.A_TE] == pytest.approx(10.0, rel=1e-12)
    mech_acc = dx[L.X_OM0:]
    assert np.max(np.abs(mech_acc)) < 1e-5  # rad/s^2 and m/s^2: balanced to rounding
    # bearings carry the mesh forces: sum of bearing forces = 0 (internal forces only)
    fb = aux[L.A_FB0:L.A_FB0 + 9].reshape(3, 3)
    assert np.abs(fb.sum(axis=0)).max() < 1e-6 * f2


# ------------------------------------------------------------ energy consistency --------
def test_linearised_stiffness_symmetric_and_kernel_consistent():
    """K from linear.py is symmetric, and equals -M d(acc)/dq of the kernel (central
    differences at a loaded, in-contact state with constant mesh stiffness)."""
    P = paper_preset().with_overrides({"stage1.stiffness_ratio": 0.0,
                                       "stage2.stiffness_ratio": 0.0,
                                       "stage1.te_amplitude": 0.0, "stage2.te_amplitude": 0.0})
    sim = Simulator(P)
    sim.reset(1000.0, 10.0)
    M, C, K = linearized_mechanics(sim.p)
    assert np.allclose(K, K.T, rtol=0, atol=1e-9 * np.abs(K).max())
    assert np.allclose(C, C.T, rtol=0, atol=1e-9 * np.abs(C).max())
    q_idx = [L.X_TH0 + i for i in range(8)] + [L.X_U0 + i for i in range(9)]
    x0 = sim.x.copy()
    x0[L.X_OM0:] = 0.0  # no velocity: isolate stiffness
    x0[L.X_ID:L.X_IQ + 1] = 0.0
    Knum = np.zeros((17, 17))
    dx = np.zeros(L.N_STATE)
    aux = np.zeros(L.N_AUX)
    ext = np.zeros(L.N_EXT)
    for j, qi in enumerate(q_idx):
        h = 1e-9 if j < 8 else 1e-10
        acc = []
        for sgn in (1, -1):
            x = x0.copy()
            x[qi] += sgn * h
            rhs(x, 0.0, 0.0, ext, sim.p, sim.ip, dx, aux)
            acc.append(np.concatenate([dx[L.X_OM0:L.X_OM0 + 8], dx[L.X_V0:L.X_V0 + 9]]))
        Knum[:, j] = -np.diag(M) * (acc[0] - acc[1]) / (2 * h)
    scale = np.abs(K).max()
    assert np.abs(Knum - K).max() < 1e-5 * scale
    assert np.abs(Knum - Knum.T).max() < 1e-5 * scale


# --------------------------------------------------------------- the integrator ---------
def _oracle_run(p, ip, x0, c0, ic0, ext, n_periods, rtol=1e-11):
    """The same discrete controller, with solve_ivp (DOP853) between control instants."""
    x, c, ic = x0.copy(), c0.copy(), ic0.copy()
    dx = np.zeros(L.N_STATE)
    aux = np.zeros(L.N_AUX)
    ts = p[L.P_TS]

    for _ in range(n_periods):
        control_update(x, c, ic, p, ip, 0.0, 0.0)
        ua, ub = c[L.C_UA], c[L.C_UB]

        def f(t, y, ua=ua, ub=ub):
            rhs(y, ua, ub, ext, p, ip, dx, aux)
            return dx.copy()

        atol = np.abs(x) * 0 + 1e-14
        atol[L.X_U0:L.X_U0 + 9] = atol[L.X_V0:] = 1e-16
        sol = solve_ivp(f, (0.0, ts), x, method="DOP853", rtol=rtol, atol=atol)
        assert sol.success
        x = sol.y[:, -1].copy()
        ic[L.IC_K] += 1
    return x


def _rk4_run(P, dt, n_periods, x0, c0, ic0, ext, integrator="rk4"):
    p, ip = P.lower(dt, integrator)
    x, c, ic = x0.copy(), c0.copy(), ic0.copy()
    rec = np.zeros((n_periods, L.N_REC))
    run_lane(x, c, ic, p, ip, np.zeros((n_periods, 2)), np.tile(ext, (n_periods, 1)), rec,
             np.zeros(WORK_SHAPE))
    return x


def _start():
    P = paper_preset()
    sim = Simulator(P)
    sim.reset(1000.0, 10.0, theta_m=0.3)
    return P, sim


def test_rk4_matches_solve_ivp_on_full_model():
    """10 ms of the full coupled model: RK4 at 10 us against DOP853 at rtol 1e-11.

    Stated error (measured): currents < 1e-6 A, speeds < 1e-7 rad/s, mesh deflections
    < 1e-12 m (mesh force < 0.002 N).
    """
    P, sim = _start()
    n = 100
    x_rk = _rk4_run(P, 10e-6, n, sim.x, sim.c, sim.ic, sim.base_ext)
    x_ref = _oracle_run(sim.p, sim.ip, sim.x, sim.c, sim.ic, sim.base_ext, n)
    assert np.abs(x_rk[:2] - x_ref[:2]).max() < 1e-6
    assert np.abs(x_rk[L.X_OM0:L.X_OM0 + 8] - x_ref[L.X_OM0:L.X_OM0 + 8]).max() < 1e-4
    aux = np.zeros(L.N_AUX)
    dx = np.zeros(L.N_STATE)
    rhs(x_rk, 0, 0, sim.base_ext, sim.p, sim.ip, dx, aux)
    f_rk = aux[L.A_FM1]
    rhs(x_ref, 0, 0, sim.base_ext, sim.p, sim.ip, dx, aux)
    assert abs(f_rk - aux[L.A_FM1]) < 0.05


def test_rk4_order_of_convergence():
    """Error against a fine reference falls as dt^4 on the time-varying model (mesh
    stiffness varies with the gear angle, currents with the electrical angle)."""
    P, sim = _start()
    n = 20
    ref = _rk4_run(P, 100e-6 / 400, n, sim.x, sim.c, sim.ic, sim.base_ext)
    dts = [100e-6 / 10, 100e-6 / 20, 100e-6 / 40]
    r = P.stage1.ratio

    def twist(x):  # stage-1 mesh deflection (torsional part), the stiff, time-varying DOF
        return x[L.X_TH0 + 1] - r * x[L.X_TH0 + 2]

    errs = []
    for dt in dts:
        x = _rk4_run(P, dt, n, sim.x, sim.c, sim.ic, sim.base_ext)
        errs.append(abs(twist(x) - twist(ref)))
    orders = [math.log(errs[i] / errs[i + 1]) / math.log(dts[i] / dts[i + 1])
              for i in range(len(errs) - 1)]
    assert all(3.7 < o < 4.4 for o in orders), (errs, orders)


def test_too_coarse_step_is_refused():
    P = paper_preset()
    Simulator(P, 20e-6)  # the largest divisor of 100 us inside the stability region
    with pytest.raises(ParameterError, match=r"dt = 2.5e-05 s is outside the RK4 stability"):
        Simulator(P, 25e-6)
    with pytest.raises(ParameterError, match=r"does not divide the control period"):
        Simulator(P, 7e-6)
    with pytest.raises(ParameterError, match=r"dt = -1e-05"):
        Simulator(P, -1e-5)


# ----------------------------------------------------------------- bad input -------------
@pytest.mark.parametrize("override, pattern", [
    ({"drivetrain.J_1": 0.0}, r"drivetrain.J_1 = 0.0 kg·m² is outside the allowed range \(0"),
    ({"drivetrain.k_2": -1.0}, r"drivetrain.k_2 = -1.0 N·m/rad is outside"),
    ({"stage1.k_mean": 0.0}, r"gear.k_mean = 0.0 N/m is outside"),
    ({"shafts.k_b1": -5.0}, r"shafts.k_b1 = -5.0 N/m is outside"),
    ({"motor.L_d": float("nan")}, r"motor.L_d = nan: must be finite"),
    ({"motor.nonsense": 1.0}, r"'motor.nonsense' is unknown; fields of 'motor'"),
    ({"rotor.J": 1.0}, r"group 'rotor' .* is unknown; allowed"),
])
def test_bad_parameters_raise_clear_errors(override, pattern):
    with pytest.raises(ParameterError, match=pattern):
        paper_preset().with_overrides(override)


@pytest.mark.parametrize("speed, torque, pattern", [
    (4775.0, 60.0, r"needs .* V and .* A \(with field weakening.*beyond the drive's voltage "
                   r"limit 63.1 V .* and current limit 654.8 A together; allowed torque: "
                   r"\[0, 44.3\] N·m at this speed; allowed speed at this torque: "
                   r"\[50.0, \d+\] rpm"),
    (1000.0, 200.0, r"torque_nm = 200.0 N·m is outside the drive's current capability"),
    (10.0, 10.0, r"speed_rpm = 10.0 rpm is outside the allowed range \[50.0, 4775.0\]"),
    (float("nan"), 10.0, r"speed_rpm = nan"),
])
def test_operating_point_beyond_capability(speed, torque, pattern):
    sim = Simulator(paper_preset())
    with pytest.raises(ParameterError, match=pattern):
        sim.reset(speed, torque)


def test_divergence_is_reported_with_records_kept():
    from ieds_gym.physics.simulator import DivergenceError

    sim = Simulator(paper_preset())
    sim.reset(1000.0, 10.0)
    ok = sim.run(50)
    assert ok.ok
    # positive feedback on the q current (gain above the loop's own): the current runs away
    # past the abort limit (2 x peak current) instead of returning NaN
    recs = []
    with pytest.raises(DivergenceError, match="phase current above the abort limit") as ei:
        for _ in range(3000):
            e = sim.c[L.C_IQ_M] - sim.c[L.C_IQ_REF]
            recs.append(sim.run(1, comp=np.array([[0.0, 2.0 * e]])).records)
    err = ei.value
    assert 10 < len(recs) < 3000
    assert np.all(np.isfinite(np.concatenate(recs))) and np.all(np.isfinite(err.records))
    assert abs(err.records[-1, L.R_IQ]) > 1000.0  # the failing period is recorded too


# ------------------------------------------------------------------ paper figures -------
def test_condition1_paper_figures(cond1):
    s = cond1.summary
    assert s["Te_mean"] == pytest.approx(10.0, rel=0.01)
    assert s["Te_pp"] == pytest.approx(2.37, rel=0.10)
    t, te = cond1.signals["t"], cond1.signals["Te"]
    sl = metrics.whole_period_window(t, 1000 * 4 / 60, t_start=0.2)
    table8 = {"f_s": 66.67, "6f_s": 400.0, "12f_s": 800.0, "f_m1": 316.67}
    spec_f, spec_a = metrics.spectrum(t[sl], te[sl])
    for name, f_paper in table8.items():
        f_peak = peak_frequency(t[sl], te[sl], f_paper)
        assert f_peak == pytest.approx(f_paper, rel=0.02), name
        # "present": the line stands well above the local spectral floor (+-10 % band)
        band = (spec_f > 0.9 * f_paper) & (spec_f < 1.1 * f_paper)
        floor = np.median(spec_a[band])
        assert s["lines"][name]["amplitude"] > 10 * floor, name
    assert s["F_mesh1_mean"] == pytest.approx(s["F_mesh1_static"], rel=0.02)
    assert s["F_mesh2_mean"] == pytest.approx(s["F_mesh2_static"], rel=0.02)
    assert s["contact_loss_substeps"] == 0
    assert np.all(cond1.signals["F_mesh1"] > 0) and np.all(cond1.signals["F_mesh2"] > 0)


def test_equilibrium_start_settles_within_0p2s(cond1):
    """Te ripple (p-p and AC RMS over equal whole-period windows) 0.2 s after the start is
    within 1 % of its settled value late in the run."""
    sig = cond1.signals
    early = metrics.summarise(cond1.records, cond1.scenario, metrics.Window(0.2))
    t, te = sig["t"], sig["Te"]
    n = 30  # electrical periods in each window
    w = int(round(n * 0.015 / 1e-4))
    i0 = int(round(0.2 / 1e-4))
    i1 = len(t) - w
    e_pp, l_pp = np.ptp(te[i0:i0 + w]), np.ptp(te[i1:i1 + w])
    e_rms, l_rms = np.std(te[i0:i0 + w]), np.std(te[i1:i1 + w])
    assert e_pp == pytest.approx(l_pp, rel=0.01)
    assert e_rms == pytest.approx(l_rms, rel=0.01)
    assert early["Te_mean"] == pytest.approx(10.0, rel=0.01)


def test_condition2_differential_shock_intensifies_torsional_response():
    res = run_scenario(condition2_differential())
    sig = res.signals
    t = sig["t"]
    before = (t >= 0.3) & (t < 0.5)
    during = (t >= 0.5) & (t < 0.6)
    te_before = sig["Te"][before].mean()
    assert te_before == pytest.approx(10.0, rel=0.02)
    assert sig["Te"][during].max() > 20.0  # the speed PI takes up most of the step
    for k in ("acc_m", "acc_1", "acc_3", "acc_4"):
        assert np.std(sig[k][during]) > 2.0 * np.std(sig[k][before]), k
    assert sig["F_mesh2"][during].max() > 1.5 * sig["F_mesh2"][before].max()
    # steady contact before the shock; the sudden release of the load at 0.6 s lets the
    # gears separate briefly (both flanks open, counted in contact_loss)
    assert sig["contact_loss"][t < 0.5].sum() == 0
    assert sig["contact_loss"][t >= 0.6].sum() > 0
