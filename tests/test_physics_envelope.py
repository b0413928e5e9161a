"""The operating envelope (field weakening, MTPA, limits), Condition 2 as in the paper, and the
force directions (one frame rotation for the installation angle, the coast flank)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from ieds_gym.analysis.simulate import run_scenario
from ieds_gym.physics import layout as L
from ieds_gym.physics.control import current_references, steady_voltage_dq
from ieds_gym.physics.equilibrium import equilibrium
from ieds_gym.physics.integrate import rhs
from ieds_gym.physics.params import ParameterError, paper_preset
from ieds_gym.physics.simulator import (
    RPM,
    Simulator,
    check_operating_point,
    max_torque_at_speed,
    steady_operating_point,
)
from ieds_gym.tasks.scenarios import condition1, condition2, operating_point


def _torque(P, i_d, i_q):
    m = P.motor
    return 1.5 * m.pole_pairs * (m.psi_f * i_q + (m.L_d - m.L_q) * i_d * i_q)


# ------------------------------------------------------------- reference currents -------
def test_below_voltage_limit_references_are_the_papers():
    """i_d* = 0 and i_q* = T / K_t exactly where the voltage suffices (Condition 1)."""
    P = paper_preset()
    p, ip = P.lower(10e-6)
    i_d, i_q, ok = current_references(10.0, 4 * 1000 * RPM, p, ip)
    assert ok and i_d == 0.0 and i_q == 10.0 / P.motor.K_t
    sim = Simulator(P)
    sim.reset(1000.0, 10.0)
    rec = sim.run(200).records
    assert np.all(rec[:, L.R_ID_REF] == 0.0)


def test_field_weakening_at_rated_point():
    """4775 rpm / 30 N·m: i_d < 0 puts the steady voltage on the limit, the torque equation
    gives 30 N·m, and the current stays below the limit."""
    P = paper_preset()
    p, ip = P.lower(10e-6)
    w_e = P.motor.pole_pairs * 4775.0 * RPM
    i_d, i_q, ok = current_references(30.0, w_e, p, ip)
    assert ok
    assert -160.0 < i_d < -100.0  # about -127 A with the paper preset
    assert _torque(P, i_d, i_q) == pytest.approx(30.0, rel=1e-12)
    u = math.hypot(*steady_voltage_dq(i_d, i_q, w_e, p))
    assert u == pytest.approx(P.control.voltage_fraction * P.inverter.u_max, rel=1e-9)
    assert math.hypot(i_d, i_q) < P.motor.i_max
    # without field weakening the same point is refused
    off = P.with_overrides({"control.field_weakening": 0})
    with pytest.raises(ParameterError, match="no field weakening"):
        check_operating_point(off, 4775.0, 30.0)


def test_mtpa_matches_brute_force_minimum_current():
    """MTPA option: for the torque, the least current magnitude over the current angle
    (scipy's bounded scalar minimiser on the torque equation), within 0.01 A."""
    P = paper_preset().with_overrides({"control.mtpa": 1})
    p, ip = P.lower(10e-6)
    m = P.motor
    for t in (10.0, 60.0, 110.0):
        i_d, i_q, ok = current_references(t, 4 * 500 * RPM, p, ip)
        assert ok and i_d < 0.0
        assert _torque(P, i_d, i_q) == pytest.approx(t, rel=1e-9)

        def current_for(angle, t=t):  # |i| that gives torque t at the angle of i from the q axis
            s, c = math.sin(angle), math.cos(angle)
            k = 1.5 * m.pole_pairs
            a, b = k * (m.L_d - m.L_q) * (-s) * c, k * m.psi_f * c  # T = a i^2 + b i
            return (-b + math.sqrt(b * b + 4 * a * t)) / (2 * a) if abs(a) > 1e-15 else t / b

        best = minimize_scalar(current_for, bounds=(0.0, 1.0), method="bounded",
                               options={"xatol": 1e-10})
        assert math.hypot(i_d, i_q) == pytest.approx(best.fun, abs=0.01)
    # the paper's i_d = 0 needs more current for the same torque
    i_d0, i_q0, _ = current_references(110.0, 0.0, *paper_preset().lower(10e-6))
    i_d1, i_q1, _ = current_references(110.0, 0.0, p, ip)
    assert math.hypot(i_d1, i_q1) < math.hypot(i_d0, i_q0) - 10.0


def test_envelope_boundary_is_the_refusal_boundary():
    """Just inside the largest torque at a speed is accepted, just beyond it refused with the
    limit at that speed in the message; the envelope falls with speed beyond base speed."""
    P = paper_preset()
    t_max = {s: max_torque_at_speed(P, s) for s in (1000.0, 3000.0, 4775.0)}
    assert t_max[1000.0] == P.motor.peak_torque
    assert t_max[4775.0] < t_max[3000.0] < P.motor.peak_torque
    assert t_max[4775.0] > P.motor.rated_torque  # the rated point lies inside
    for s, t in t_max.items():
        if t < P.motor.peak_torque:
            check_operating_point(P, s, t - 0.2)
            with pytest.raises(ParameterError, match=rf"allowed torque: \[0, {t:.1f}\] N·m at "
                                                     r"this speed"):
                check_operating_point(P, s, t + 0.2)


def test_rated_point_runs_in_field_weakening():
    """The simulator holds 4775 rpm / 30 N·m from the equilibrium start: mean torque 30 N·m,
    d current at its reference, voltage inside the inverter's circle, speed held."""
    P = paper_preset()
    sim = Simulator(P)
    sim.reset(4775.0, 30.0)
    i_d, i_q, u, ok = steady_operating_point(P, 4775.0, 30.0)
    assert ok and sim.x[L.X_ID] == i_d
    rec = sim.run(1500).records[500:]  # 0.05-0.15 s
    assert rec[:, L.R_TE].mean() == pytest.approx(30.0, rel=0.01)
    assert rec[:, L.R_ID].mean() == pytest.approx(i_d, abs=2.0)
    assert np.abs(rec[:, L.R_SPEED] / RPM - 4775.0).max() < 5.0
    assert np.hypot(rec[:, L.R_VD], rec[:, L.R_VQ]).max() <= P.inverter.u_max * (1 + 1e-12)


# ------------------------------------------------------------------- Condition 2 --------
def test_condition2_motor_torque_follows_the_shock_at_near_constant_speed():
    """Te follows 10 -> 30 N·m: its one-electrical-period mean within 5 % of 30 N·m over the
    last 80 % of the shock (instantaneous, with the ripple, within 7 % and within half a point
    of the steady ripple at 30 N·m); the speed moves by
    less than 1 %; before the shock the run is Condition 1 bit for bit."""
    res = run_scenario(condition2(duration=0.7))
    sig = res.signals
    t, te = sig["t"], sig["Te"]
    w = 150  # one electrical period at 1000 rpm, control periods
    mean = np.convolve(te, np.ones(w) / w, mode="same")
    centres = (t >= 0.52) & (t <= 0.6 - 0.5 * w * 1e-4)
    assert np.abs(mean[centres] - 30.0).max() < 0.05 * 30.0
    last = (t >= 0.52) & (t < 0.6)
    assert np.abs(te[last] - 30.0).max() < 0.07 * 30.0
    # instantaneous Te is the drive's own ripple at 30 N·m (measured 5.2 % under the shock,
    # 5.1 % in steady state at 1000 rpm / 30 N·m): the shock adds at most half a point to it
    steady = run_scenario(operating_point(1000.0, 30.0, duration=0.5)).signals
    ripple = np.abs(steady["Te"][steady["t"] >= 0.3] - 30.0).max()
    assert np.abs(te[last] - 30.0).max() < ripple + 0.005 * 30.0
    assert np.abs(sig["speed_rpm"][t >= 0.5] - 1000.0).max() < 10.0
    ref = run_scenario(condition1(duration=0.5)).signals
    assert np.array_equal(sig["Te"][t < 0.5], ref["Te"])
    assert np.array_equal(sig["F_mesh2"][t < 0.5], ref["F_mesh2"])


# ----------------------------------------------------------------- force directions -----
def _hand_directions(P, a0_deg):
    """Lines of action by hand: (drive, coast) per stage, force on the driven gear."""
    a0 = math.radians(a0_deg)
    out = []
    for g, st in ((P.stage1, 1.0), (P.stage2, -1.0)):
        sb, cb, a = math.sin(g.beta_b), math.cos(g.beta_b), g.alpha_wt
        # the y-z frame turns by a0; stage 2's tangential sign is the opposite of stage 1's
        drive = np.array([sb, cb * math.sin(a + st * a0), st * cb * math.cos(a + st * a0)])
        coast = np.array([sb, -cb * math.sin(a - st * a0), st * cb * math.cos(a - st * a0)])
        out.append((drive, coast))
    return out


@pytest.mark.parametrize("a0_deg", [0.0, 3.5])
@pytest.mark.parametrize("torque", [10.0, -10.0])
def test_static_mesh_and_bearing_forces_both_flanks(torque, a0_deg):
    """Static equilibrium with a driving (drive flank) and a braking (coast flank) torque:
    mesh forces T / (R_b cos b_b), bearing forces -F n / +F n with n computed by hand, every
    acceleration zero."""
    P = paper_preset().with_overrides({
        "stage1.stiffness_ratio": 0.0, "stage2.stiffness_ratio": 0.0,
        "stage1.te_amplitude": 0.0, "stage2.te_amplitude": 0.0,
        "shafts.installation_angle_deg": a0_deg})
    p, ip = P.lower(10e-6)
    x, _, _ = equilibrium(p, ip, 1000.0 * RPM, torque)
    ext = np.zeros(L.N_EXT)
    ext[7] = -torque * P.ratio
    dx = np.zeros(L.N_STATE)
    aux = np.zeros(L.N_AUX)
    rhs(x, 0.0, 0.0, ext, p, ip, dx, aux)
    f1 = torque / (P.stage1.r_bp * math.cos(P.stage1.beta_b))
    f2 = torque * P.stage1.ratio / (P.stage2.r_bp * math.cos(P.stage2.beta_b))
    assert aux[L.A_FM1] == pytest.approx(f1, rel=1e-9)
    assert aux[L.A_FM2] == pytest.approx(f2, rel=1e-9)
    (d1, c1), (d2, c2) = _hand_directions(P, a0_deg)
    n1, n2 = (d1, d2) if torque > 0 else (c1, c2)
    fb = aux[L.A_FB0:L.A_FB0 + 9].reshape(3, 3)  # k u: the bearing carries the mesh force
    assert fb[0] == pytest.approx(-f1 * n1, rel=1e-9, abs=1e-9)
    assert fb[1] == pytest.approx(f1 * n1 - f2 * n2, rel=1e-9, abs=1e-9)
    assert fb[2] == pytest.approx(f2 * n2, rel=1e-9, abs=1e-9)
    assert np.abs(dx[L.X_OM0 + 1:L.X_OM0 + 8]).max() < 1e-5
    assert np.abs(dx[L.X_V0:]).max() < 1e-5
    # either flank pushes the gears apart: the driven gear's radial force is the same sign
    # (without the frame rotation, the same value) for both torque signs
    assert f2 * n2[1] > 0
    if a0_deg == 0.0:
        assert f2 * n2[1] == pytest.approx(abs(f2) * math.cos(P.stage2.beta_b)
                                           * math.sin(P.stage2.alpha_wt), rel=1e-12)


def test_installation_angle_is_one_frame_rotation():
    """Turning a_a0 rotates all four lines of action by the same angle in the y-z plane."""
    P0 = paper_preset().with_overrides({"shafts.installation_angle_deg": 0.0})
    P1 = paper_preset()
    p0, p1 = P0.lower(10e-6).p, P1.lower(10e-6).p
    a0 = math.radians(P1.shafts.installation_angle_deg)
    for idx in (L.P_MESH1 + L.M_NX, L.P_MESH2 + L.M_NX, L.P_NC1, L.P_NC2):
        y0, z0 = p0[idx + 1], p0[idx + 2]
        y1, z1 = p1[idx + 1], p1[idx + 2]
        turn = math.atan2(y1, z1) - math.atan2(y0, z0)  # angle from the z axis towards y
        assert turn == pytest.approx(a0, abs=1e-12)
        assert p1[idx] == p0[idx]


def test_coast_flank_coupling_is_symmetric():
    """The stiffness seen in coast contact (central differences of the kernel at the braking
    equilibrium) is symmetric: the coast flank derives from its own potential."""
    P = paper_preset().with_overrides({"stage1.stiffness_ratio": 0.0,
                                       "stage2.stiffness_ratio": 0.0,
                                       "stage1.te_amplitude": 0.0, "stage2.te_amplitude": 0.0})
    p, ip = P.lower(10e-6)
    x0, _, _ = equilibrium(p, ip, 0.0, -10.0)
    x0[L.X_ID:L.X_IQ + 1] = 0.0
    masses = np.concatenate([p[L.P_J0:L.P_J0 + 8], np.repeat(p[L.P_M0:L.P_M0 + 3], 3)])
    q_idx = [L.X_TH0 + i for i in range(8)] + [L.X_U0 + i for i in range(9)]
    dx = np.zeros(L.N_STATE)
    aux = np.zeros(L.N_AUX)
    ext = np.zeros(L.N_EXT)
    K = np.zeros((17, 17))
    for j, qi in enumerate(q_idx):
        h = 1e-9 if j < 8 else 1e-10
        acc = []
        for sgn in (1, -1):
            x = x0.copy()
            x[qi] += sgn * h
            rhs(x, 0.0, 0.0, ext, p, ip, dx, aux)
            assert aux[L.A_DELTA1] < -p[L.P_MESH1 + L.M_B]  # still on the coast flank
            acc.append(np.concatenate([dx[L.X_OM0:L.X_OM0 + 8], dx[L.X_V0:L.X_V0 + 9]]))
        K[:, j] = -masses * (acc[0] - acc[1]) / (2 * h)
    assert np.abs(K - K.T).max() < 1e-5 * np.abs(K).max()


def test_params_fields_validate():
    with pytest.raises(ParameterError, match=r"control.mtpa = 2 - is outside"):
        paper_preset().with_overrides({"control.mtpa": 2})
    assert dataclasses.replace(paper_preset().control, field_weakening=0).field_weakening == 0


def test_random_scenario_draws_over_the_envelope():
    """scenario="random" draws up to the rated speed and torque; a field-weakening draw steps
    like any other (finite, not terminated, mean torque held)."""
    from ieds_gym.envs import IEDSEnv
    from ieds_gym.tasks.scenarios import RANDOM_SPEED_RPM, RANDOM_TORQUE_NM

    assert RANDOM_SPEED_RPM[1] == paper_preset().motor.rated_speed_rpm
    assert RANDOM_TORQUE_NM[1] == paper_preset().motor.rated_torque
    env = IEDSEnv(scenario="random", episode_duration=0.01)
    speeds = []
    for seed in range(6):
        _, info = env.reset(seed=seed)
        speeds.append(info["speed_ref_rpm"])
        check_operating_point(paper_preset(), info["speed_ref_rpm"], info["load_torque_nm"])
    assert max(speeds) > 3000.0  # beyond v1's range (300-3000 rpm)
    _, info = env.reset(seed=0, options={"speed_rpm": 4700.0, "torque_nm": 30.0})
    te = []
    for _ in range(100):
        obs, _, terminated, _, info = env.step(np.zeros(2, np.float32))
        assert not terminated and np.all(np.isfinite(obs))
        te.append(info["Te"])
    assert np.mean(te) == pytest.approx(30.0, rel=0.03)
