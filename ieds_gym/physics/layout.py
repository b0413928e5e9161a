"""Index layout of the flat arrays shared by the kernels: parameters, state, controller, records.

One source of truth for names, units and positions. Module-level integer constants are
compile-time constants inside numba kernels.
"""

from __future__ import annotations

# ---------------------------------------------------------------- continuous state (36) ---
# Electrical (2), torsional angles (8) and speeds (8), planar displacements (9) and velocities (9).
X_ID, X_IQ = 0, 1
X_TH0 = 2  # theta_m, theta_1, theta_2, theta_3, theta_4, theta_w1, theta_w2, theta_v
X_OM0 = 10  # their angular velocities
X_U0 = 18  # x1 y1 z1 x2 y2 z2 x3 y3 z3 (shaft centroid displacements)
X_V0 = 27  # their velocities
N_STATE = 36
TORSIONAL_NAMES = ("m", "1", "2", "3", "4", "w1", "w2", "v")
PLANAR_NAMES = ("x1", "y1", "z1", "x2", "y2", "z2", "x3", "y3", "z3")
STATE_NAMES = (
    ("i_d", "A"), ("i_q", "A"),
    *[(f"theta_{n}", "rad") for n in TORSIONAL_NAMES],
    *[(f"omega_{n}", "rad/s") for n in TORSIONAL_NAMES],
    *[(f"u_{n}", "m") for n in PLANAR_NAMES],
    *[(f"v_{n}", "m/s") for n in PLANAR_NAMES],
)

# ------------------------------------------------------------- discrete controller (C) ---
C_INT_W = 0  # speed PI integrator, N·m
C_INT_D = 1  # d current PI integrator, V
C_INT_Q = 2  # q current PI integrator, V
C_CMD_A = 3  # alpha-beta voltage command computed last period (applied this period), V
C_CMD_B = 4
C_UA = 5  # alpha-beta voltage applied to the motor over the current period, V
C_UB = 6
C_WREF = 7  # speed reference, rad/s (mechanical)
C_T = 8  # time at the start of the current period, s
C_ID_M = 9  # latest sample (taken at the end of each period): offset-corrupted d-q currents, A
C_IQ_M = 10
C_ID_REF = 11  # current references, A
C_IQ_REF = 12
C_TH_E = 13  # sampled rotor electrical angle, rad
C_W_M = 14  # sampled mechanical speed, rad/s
C_VD = 15  # d-q voltage command (after limit), V
C_VQ = 16
C_COMP_D = 17  # harmonic compensation voltage applied (input), V
C_COMP_Q = 18
C_SAT = 19  # 1.0 when the voltage limit was active this period
C_K = 20  # index of the current control period (time = C_K * T_s)
C_TE_EST = 21  # torque estimated from the sampled currents, N·m
C_TFF = 22  # torque demand fed forward this period (external input E_TFF), N·m
N_CTRL = 23

# Status codes returned by the kernels
ST_OK, ST_NONFINITE, ST_OVERCURRENT, ST_MESH = 0, 1, 2, 3
STATUS_TEXT = {ST_OK: "ok", ST_NONFINITE: "state became non-finite",
               ST_OVERCURRENT: "phase current above the abort limit",
               ST_MESH: "mesh deflection beyond 20 half-backlashes (gears diverged)"}

# -------------------------------------------------------------- external inputs (E) ---
# External torques held over a control period, N·m, on each torsional DOF, positive in the
# DOF's driven direction (a load is negative); then the vehicle's torque demand.
E_TFF = 8  # torque demand added to the speed loop's output (feed-forward), N·m
N_EXT = 9

# --------------------------------------------------------------- per-period record (R) ---
R_T = 0
R_TE = 1  # true electromagnetic torque, eq. 6 on the true currents, N·m
R_ID, R_IQ = 2, 3  # true currents, A
R_ID_M, R_IQ_M = 4, 5  # sampled currents, A
R_SPEED = 6  # motor speed, rad/s
R_FM1, R_FM2 = 7, 8  # dynamic mesh forces (normal, along the line of action), N
R_FB0 = 9  # bearing forces k u + c v, shafts 1-3 x (x, y, z), N (9 entries)
R_ACC0 = 18  # angular accelerations m, 1, 2, 3, 4, rad/s^2 (5 entries)
R_VD, R_VQ = 23, 24  # d-q voltage command incl. compensation, V
R_COMP_D, R_COMP_Q = 25, 26  # compensation voltage, V
R_CONTACT_LOSS = 27  # substeps of this period with a mesh inside its backlash (count)
R_TH_E = 28  # electrical angle, rad
R_ID_REF, R_IQ_REF = 29, 30
R_TE_EST = 31  # torque estimated from sampled currents, N·m
N_REC = 32

# ------------------------------------------------------------------- auxiliary (A) ---
# Written by the right-hand side at every evaluation.
A_TE, A_FM1, A_FM2 = 0, 1, 2
A_FB0 = 3  # 9 bearing forces
A_DELTA1, A_DELTA2 = 12, 13  # mesh deflections, m
N_AUX = 14

# ---------------------------------------------------------------------- params (P) ---
P_POLE_PAIRS = 0
P_RS, P_LD, P_LQ, P_PSI = 1, 2, 3, 4
P_UDC = 5
P_DU = 6  # dead-time + device error amplitude, V
P_ITH = 7
P_DCA, P_DCB, P_DCC = 8, 9, 10
P_OFFA, P_OFFB = 11, 12
P_KPD, P_KPQ, P_KID, P_KIQ = 13, 14, 15, 16
P_KPW, P_KIW = 17, 18
P_KT = 19
P_TMAX = 20
P_TS = 21
P_DT = 22
P_DELAY_COMP = 23
P_J0 = 24  # 8 inertias
P_K1, P_K2, P_KS, P_KW = 32, 33, 34, 35
P_C1, P_C2, P_CS, P_CW = 36, 37, 38, 39
P_M0 = 40  # 3 shaft masses
P_KB0 = 43  # 3 bearing stiffnesses
P_CB0 = 46  # 3 bearing dampings
P_MESH1 = 49
P_MESH2 = 64
# Offsets inside a mesh block
M_RBP, M_RBG = 0, 1  # base radius x cos(beta_b), m
M_Z = 2  # driving-gear teeth
M_KM = 3  # mean stiffness, N/m
M_S = 4  # stiffness ratio
M_CCOEF = 5  # 2 zeta sqrt(m_e), sqrt(kg)
M_EA = 6  # TE amplitude, m
M_CPHI, M_SPHI = 7, 8  # cos and sin of the stiffness phase
M_B = 9  # half backlash, m
M_NX, M_NY, M_NZ = 10, 11, 12  # drive-flank line of action (force on the driven gear)
M_CPHI0, M_SPHI0 = 13, 14  # cos and sin of the TE phase
MESH_BLOCK = 15
P_IABORT = 79  # current magnitude that counts as physical failure, A
P_IMAX = 80  # current limit of the reference generator, A
P_UREF = 81  # steady-state voltage available to the references (field weakening), V
P_EINV = 82  # mean inverter error at large current (fundamental, 4 du / pi), V
P_FW = 83  # 1.0: field weakening beyond the voltage limit; 0.0: none
P_MTPA = 84  # 1.0: MTPA references below the voltage limit; 0.0: i_d = 0
P_NC1 = 85  # coast-flank line of action of stage 1 (x, y, z), force on the driven gear
P_NC2 = 88  # coast-flank line of action of stage 2
N_PARAMS = 91

# Shaft and torsional DOF each gear sits on: (theta index, planar shaft index)
MESH1_P, MESH1_G = 1, 2  # gear 1 (shaft 1) drives gear 2 (shaft 2)
MESH2_P, MESH2_G = 3, 4  # gear 3 (shaft 2) drives gear 4 (shaft 3)
