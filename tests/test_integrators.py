"""The two integration schemes and the continuous inverter error.

* the multirate default against the monolithic RK4 at 2.5 us (the reference) and against RK4
  at the same dt, at 1000 and 4500 rpm: Te p-p, the f_s / 6 f_s / 12 f_s lines, mesh-force p-p
  and pinion acceleration p-p (docs/MODEL.md §9.3);
* its order of convergence (second: velocity Verlet in the mechanics);
* the continuous inverter error against ``solve_ivp`` with the same discrete controller, at
  1000, 3000 and 4500 rpm (docs/MODEL.md §9.2), and how far the held error of v0 is from it;
* the divergence check reads the final state of a step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy.integrate import solve_ivp

from ieds_gym.analysis import metrics
from ieds_gym.physics import layout as L
from ieds_gym.physics.control import control_update
from ieds_gym.physics.integrate import (
    _W_AUX,
    ROTATE_MAX,
    WORK_SHAPE,
    check_state,
    rhs,
    rotate,
    run_lane,
    step_period,
    turn,
)
from ieds_gym.physics.motor import (
    TANH_SATURATION,
    inv_clarke,
    inv_park,
    inverter_error_ab,
    smooth_sign,
)
from ieds_gym.physics.params import ParameterError, multirate_steps, paper_preset
from ieds_gym.physics.simulator import Simulator

# the paper drive (115 V DC bus) at every speed: at 4500 rpm and 10 N·m it runs in field
# weakening (i_d < 0, checked in test_4500_rpm_runs_in_field_weakening)
POINTS: dict[int, dict[str, float]] = {1000: {}, 3000: {}, 4500: {}}


def _records(rpm: float, dt: float, integrator: str, duration: float, torque: float = 10.0):
    sim = Simulator(paper_preset().with_overrides(POINTS[rpm]), dt, integrator)
    sim.reset(rpm, torque, theta_m=0.3)
    return sim.run(int(round(duration / 1e-4))).records


def _figures(rec: np.ndarray, rpm: float, t_start: float = 0.05) -> dict[str, float]:
    v = L.RECORD.view(rec)
    t = v["t"]
    fs = rpm * 4 / 60
    sl = metrics.whole_period_window(t, fs, t_start=t_start)
    out = {"Te_pp": float(np.ptp(v["Te"][sl]))}
    for name, k in (("f_s", 1), ("6f_s", 6), ("12f_s", 12)):
        out[name] = metrics.line_amplitude(t[sl], v["Te"][sl], k * fs)
    out["F_mesh1_pp"] = float(np.ptp(v["F_mesh1"][sl]))
    out["F_mesh2_pp"] = float(np.ptp(v["F_mesh2"][sl]))
    out["acc_1_pp"] = float(np.ptp(v["acc"][sl, 1]))
    return out


# the accuracy budget for the fast scheme against RK4 at 2.5 us
TOLERANCE = {"Te_pp": 0.002, "f_s": 0.005, "6f_s": 0.005, "12f_s": 0.005,
             "F_mesh1_pp": 0.005, "F_mesh2_pp": 0.005, "acc_1_pp": 0.02}


@pytest.fixture(scope="module")
def reference():
    """RK4 at 2.5 us over 0.25 s (the reference), per speed."""
    return {rpm: _records(rpm, 2.5e-6, "rk4", 0.25) for rpm in (1000, 4500)}


@pytest.mark.parametrize("rpm", [1000, 4500])
def test_multirate_matches_rk4_reference(reference, rpm):
    """Measured (docs/MODEL.md §9.3): worst errors -0.04 % (lines), -0.11 % (mesh force p-p),
    -1.19 % (pinion acceleration p-p, 4500 rpm)."""
    ref = _figures(reference[rpm], rpm)
    got = _figures(_records(rpm, 10e-6, "multirate", 0.25), rpm)
    for k, tol in TOLERANCE.items():
        assert got[k] == pytest.approx(ref[k], rel=tol), (k, got[k] / ref[k] - 1)


@pytest.mark.parametrize("rpm", [1000, 4500])
def test_multirate_and_rk4_agree_at_the_same_dt(reference, rpm):
    """Both schemes at 10 us land within the budget of the reference and of each other."""
    ref = _figures(reference[rpm], rpm)
    rk4 = _figures(_records(rpm, 10e-6, "rk4", 0.25), rpm)
    mr = _figures(_records(rpm, 10e-6, "multirate", 0.25), rpm)
    for k, tol in TOLERANCE.items():
        assert rk4[k] == pytest.approx(ref[k], rel=tol), (k, rk4[k] / ref[k] - 1)
        assert mr[k] == pytest.approx(rk4[k], rel=tol), (k, mr[k] / rk4[k] - 1)


def test_multirate_second_order():
    """The stage-1 mesh twist after 20 periods converges as dt^2 (Verlet mechanics) to the
    RK4 solution at 0.25 us."""
    P = paper_preset()
    sim = Simulator(P)
    sim.reset(1000.0, 10.0, theta_m=0.3)
    r = P.stage1.ratio

    def twist(dt, integrator):
        p, ip = P.lower(dt, integrator)
        x, c, ic = sim.x.copy(), sim.c.copy(), sim.ic.copy()
        n = 20
        run_lane(x, c, ic, p, ip, np.zeros((n, 2)), np.tile(sim.base_ext, (n, 1)),
                 np.zeros((n, L.N_REC)), np.zeros(WORK_SHAPE))
        return x[L.X_TH0 + 1] - r * x[L.X_TH0 + 2]

    ref = twist(100e-6 / 400, "rk4")
    dts = [100e-6 / 10, 100e-6 / 20, 100e-6 / 40]
    errs = [abs(twist(dt, "multirate") - ref) for dt in dts]
    orders = [math.log(errs[i] / errs[i + 1]) / math.log(2) for i in range(2)]
    assert all(1.7 < o < 2.4 for o in orders), (errs, orders)


def test_rotate_is_the_angle_addition_to_rounding():
    """integrate.rotate (Taylor polynomials of the increment) against sin/cos of the sum, over
    the whole range of increments it takes and angles as large as the mesh phases get."""
    @njit
    def both(phis, ds, out):
        for i in range(phis.shape[0]):
            s, c = rotate(math.sin(phis[i]), math.cos(phis[i]), ds[i])
            out[i, 0] = s - math.sin(phis[i] + ds[i])
            out[i, 1] = c - math.cos(phis[i] + ds[i])

    rng = np.random.default_rng(0)
    n = 200_000
    phis = rng.uniform(-3e5, 3e5, n)
    ds = rng.uniform(-ROTATE_MAX, ROTATE_MAX, n)
    ds[:4] = [ROTATE_MAX, -ROTATE_MAX, 0.0, 1e-300]
    phis[: n // 2] = rng.uniform(-4.0, 4.0, n // 2)
    out = np.zeros((n, 2))
    both(phis, ds, out)
    # the reference rounds phi + d before its sin/cos: off by up to ulp(phi) itself
    assert np.max(np.abs(out[: n // 2])) < 1.5e-15  # |phi + d| < 4.25: ulp 8.9e-16
    assert np.max(np.abs(out)) < 6e-11  # |phi| up to 3e5: ulp 5.8e-11


def test_turn_rotates_small_increments_and_evaluates_large_ones():
    """integrate.turn: rotate() up to ROTATE_MAX, the angle's own sin/cos beyond."""
    @njit
    def both(phi, d):
        s, c = turn(math.sin(phi), math.cos(phi), d, phi + d)
        r = rotate(math.sin(phi), math.cos(phi), d)
        return s, c, r[0], r[1]

    for d in (0.1, -ROTATE_MAX):
        s, c, rs, rc = both(1.3, d)
        assert (s, c) == (rs, rc)
    for d in (np.nextafter(ROTATE_MAX, 1.0), -2.0, 40.0):
        s, c, _, _ = both(1.3, d)
        assert (s, c) == (math.sin(1.3 + d), math.cos(1.3 + d))


def test_multirate_steps_per_step_size():
    """The default dt = 10 us: RK4 steps of 20 us over three Verlet steps of 6.67 us; odd
    T_s / dt (dt = 20 us): steps of dt over two of dt / 2."""
    assert multirate_steps(10) == (5, 15)
    assert multirate_steps(20) == (10, 30)
    assert multirate_steps(5) == (5, 10)
    assert Simulator(paper_preset()).ip[L.IP_NSUB_M] == 15


def test_unknown_integrator_is_refused():
    with pytest.raises(ParameterError, match=r"integrator = 'euler' is unknown; allowed: "):
        Simulator(paper_preset(), 10e-6, "euler")


# ------------------------------------------------------------ the inverter error ---------
def test_smooth_sign_is_tanh_bit_for_bit():
    @njit
    def both(xs, out):
        for i in range(xs.shape[0]):
            out[i, 0] = smooth_sign(xs[i])
            out[i, 1] = math.tanh(xs[i])

    xs = np.concatenate([np.linspace(-60, 60, 200_001),
                         np.nextafter(TANH_SATURATION, 0) * np.array([1, -1]),
                         [TANH_SATURATION, -TANH_SATURATION, 19.0615, 19.0616]])
    out = np.zeros((xs.size, 2))
    both(xs, out)
    assert np.array_equal(out[:, 0], out[:, 1])


def _oracle_lines(rpm: float, duration: float, held: bool,
                  torque: float = 10.0) -> dict[str, float]:
    """Te lines from solve_ivp (DOP853, rtol 1e-9) between the control instants of the same
    discrete controller. ``held``: the v0 model, the inverter error of the period-start currents
    held over the period (emulated with an ideal inverter plus that error in the command)."""
    sim = Simulator(paper_preset().with_overrides(POINTS.get(rpm, {})))
    sim.reset(rpm, torque, theta_m=0.3)
    p, ip, ext = sim.p, sim.ip, sim.base_ext
    x, c, ic = sim.x.copy(), sim.c.copy(), sim.ic.copy()
    p_ideal = p.copy()
    p_ideal[[L.P_DU, L.P_DCA, L.P_DCB, L.P_DCC]] = 0.0
    dx = np.zeros(L.N_STATE)
    aux = np.zeros(L.N_AUX)
    n = int(round(duration / 1e-4))
    t, te = np.zeros(n), np.zeros(n)
    atol = np.full(L.N_STATE, 1e-12)
    atol[L.X_U0:L.X_U0 + 9] = atol[L.X_V0:] = 1e-16
    for k in range(n):
        control_update(x, c, ic, p, ip, 0.0, 0.0)
        ua, ub, pk = c[L.C_UA], c[L.C_UB], p
        if held:
            th_e = ip[L.IP_POLE_PAIRS] * x[L.X_TH0]
            i_al, i_be = inv_park(x[L.X_ID], x[L.X_IQ], math.sin(th_e), math.cos(th_e))
            ea, eb = inverter_error_ab(*inv_clarke(i_al, i_be), p)
            ua, ub, pk = ua + ea, ub + eb, p_ideal
        t[k] = k * 1e-4
        te[k] = 1.5 * ip[L.IP_POLE_PAIRS] * (p[L.P_PSI] * x[L.X_IQ]
                                             + (p[L.P_LD] - p[L.P_LQ]) * x[L.X_ID] * x[L.X_IQ])

        def f(_t, y, ua=ua, ub=ub, pk=pk):
            rhs(y, ua, ub, ext, pk, ip, dx, aux)
            return dx.copy()

        sol = solve_ivp(f, (0.0, 1e-4), x, method="DOP853", rtol=1e-9, atol=atol)
        assert sol.success
        x = sol.y[:, -1].copy()
        ic[L.IC_K] += 1
    fs = rpm * 4 / 60
    sl = metrics.whole_period_window(t, fs, t_start=0.0)
    return {name: metrics.line_amplitude(t[sl], te[sl], k * fs)
            for name, k in (("f_s", 1), ("6f_s", 6), ("12f_s", 12))}


# four electrical periods at each speed
DURATION = {1000: 0.06, 3000: 0.02, 4500: 0.0134, 4775: 0.0126}


@pytest.mark.slow
@pytest.mark.parametrize(("rpm", "torque"), [(1000, 10.0), (3000, 10.0), (4500, 10.0),
                                             (4775, 30.0)])
def test_continuous_inverter_error_lines_match_solve_ivp(rpm, torque):
    """Te lines f_s / 6 f_s / 12 f_s of the simulator (multirate default) within 2 % of a
    solve_ivp integration of the same equations with the continuous inverter error; 4500 rpm
    runs in mild and the rated point 4775 rpm / 30 N·m in deep field weakening.
    Measured (docs/MODEL.md §9.2): within 0.1 %; the held error of v0 is off by up to 15 %."""
    ref = _oracle_lines(rpm, DURATION[rpm], held=False, torque=torque)
    sim = Simulator(paper_preset().with_overrides(POINTS.get(rpm, {})))
    sim.reset(rpm, torque, theta_m=0.3)
    rec = sim.run(int(round(DURATION[rpm] / 1e-4))).records
    v = L.RECORD.view(rec)
    fs = rpm * 4 / 60
    sl = metrics.whole_period_window(v["t"], fs, t_start=0.0)
    for name, k in (("f_s", 1), ("6f_s", 6), ("12f_s", 12)):
        got = metrics.line_amplitude(v["t"][sl], v["Te"][sl], k * fs)
        print(f"{rpm} rpm {torque} N·m {name}: {got:.5f} vs {ref[name]:.5f} "
              f"({100 * (got / ref[name] - 1):+.4f} %)")
        assert got == pytest.approx(ref[name], rel=0.02), (name, got / ref[name] - 1)


def test_4500_rpm_runs_in_field_weakening():
    """The 4500 rpm checks above exercise the field-weakening controller: the d reference is
    well below zero there (i_d = 0 below the voltage limit, as at 1000 rpm)."""
    for rpm, in_fw in ((1000, False), (4500, True)):
        sim = Simulator(paper_preset().with_overrides(POINTS[rpm]))
        sim.reset(rpm, 10.0, theta_m=0.3)
        i_d_ref = L.RECORD.view(sim.run(50).records)["i_d_ref"]
        if in_fw:
            assert np.all(i_d_ref < -10.0), i_d_ref.max()  # measured -12 A
        else:
            assert np.all(i_d_ref == 0.0)


@pytest.mark.slow
def test_held_inverter_error_is_distinguishable_at_3000_rpm():
    """The oracle comparison above can fail: the v0 model (error held from the period-start
    currents) misses the 12 f_s line at 3000 rpm by more than the 2 % budget."""
    cont = _oracle_lines(3000, DURATION[3000], held=False)
    held = _oracle_lines(3000, DURATION[3000], held=True)
    assert abs(held["12f_s"] / cont["12f_s"] - 1) > 0.02


# ------------------------------------------------------------ the divergence check -------
@pytest.mark.parametrize("integrator", ["multirate", "rk4"])
def test_step_leaves_the_auxiliaries_of_the_final_state(integrator):
    """What check_state reads after a period (the mesh deflections in work[_W_AUX]) is the
    right-hand side at the final state x, not at an intermediate stage. (The multirate
    scheme's last mesh *force* there holds the damping of the predicted velocity.)"""
    sim = Simulator(paper_preset(), 10e-6, integrator)
    sim.reset(3000.0, 10.0)
    work = np.zeros(WORK_SHAPE)
    rec = np.zeros(L.N_REC)
    for _ in range(3):
        assert step_period(sim.x, sim.c, sim.ic, sim.p, sim.ip, 0.0, 0.0, sim.base_ext, rec,
                           work) == L.ST_OK
    aux = np.zeros(L.N_AUX)
    rhs(sim.x, 0.0, 0.0, sim.base_ext, sim.p, sim.ip, np.zeros(L.N_STATE), aux)
    for a in (L.A_DELTA1, L.A_DELTA2):
        assert work[_W_AUX, a] == pytest.approx(aux[a], rel=1e-12, abs=1e-18)


def test_check_state_thresholds_on_the_state_it_is_given():
    sim = Simulator(paper_preset())
    sim.reset(1000.0, 10.0)
    p, b1 = sim.p, sim.p[L.P_MESH1 + L.M_B]
    aux = np.zeros(L.N_AUX)
    for factor, expected in ((19.0, L.ST_OK), (21.0, L.ST_MESH)):
        aux[L.A_DELTA1] = factor * b1
        assert check_state(sim.x, p, aux) == expected
