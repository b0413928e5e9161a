"""Layouts of the flat arrays shared by the kernels.

The float64 arrays: state, controller, parameters, records and auxiliaries; the int64 arrays:
the integer parameters (pole pairs, teeth, sub-step counts, integrator and option codes) and
the controller's integer state (period index, saturation flag).

Each layout is one declared list of slots (name, size, unit, description) over one flat
array of one scalar type; offsets are allocated in declaration order, so adding a slot is one
line here and nothing else moves by hand. A quantity that is an integer goes to an int64
layout (``IPARAMS``, ``ICTRL``, ``IMESH``): it is stored exactly, cannot pick up a fraction,
and a kernel that reads it gets an integer (loop counts, codes) without a cast. The kernels
keep flat contiguous arrays (cheap to batch; MuJoCo's model and data likewise keep integer
and real fields in separate typed arrays): the parameters reach them as the pair ``(p, ip)``
(float64, int64), the controller state as ``(c, ic)``. They index the arrays through the
module-level integer constants below (``X_ID``, ``P_RS``, ``IP_POLE_PAIRS``, ``IC_K``, ...),
which numba freezes as compile-time constants; the prefix names the array (``P_`` indexes
``p``, ``IP_`` indexes ``ip``). Python code reads the same arrays through named views instead
of raw column slices::

    RECORD.view(rec)["F_bearing"]   # (n, 9) bearing forces, N, a view into rec
    PARAMS.view(p)["mesh1"]["k_mean"]
    IPARAMS.view(ip)["mesh1"]["z_p"]

The records stay one float64 array although one column counts sub-steps
(``contact_loss``): they are the per-sample signals every analysis slices by time, and a
count below 2**53 is exact in float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The scalar types a layout's flat array may have.
SCALARS = (np.float64, np.int64)
#: What ``Layout.full`` fills an int64 array with by default: no slot legitimately holds it,
#: so a slot left unwritten is found (the float64 arrays use NaN).
INT_UNSET = np.iinfo(np.int64).min


@dataclass(frozen=True)
class Slot:
    """One declared slot of a layout: ``size`` consecutive entries from ``offset``."""

    name: str
    offset: int
    size: int
    unit: str
    doc: str
    sub: Layout | None = None  # a nested block (the mesh block inside the parameters)


class Layout:
    """An ordered list of slots over one flat vector of ``scalar`` (float64 or int64);
    offsets are allocated on ``add``.
    """

    def __init__(self, name: str, scalar: type = np.float64):
        if scalar not in SCALARS:
            raise ValueError(f"layout {name}: scalar = {scalar!r} must be one of {SCALARS}")
        self.name = name
        self.scalar = np.dtype(scalar)
        self.slots: list[Slot] = []
        self.size = 0

    def add(self, name: str, unit: str, doc: str = "", size: int = 1,
            sub: Layout | None = None) -> int:
        """Declare the next slot and return its offset."""
        if sub is not None:
            if sub.scalar != self.scalar:
                raise ValueError(f"layout {self.name}: slot {name!r}: block {sub.name} holds "
                                 f"{sub.scalar}, this layout {self.scalar}")
            size = sub.size
        if any(s.name == name for s in self.slots):
            raise ValueError(f"layout {self.name}: slot {name!r} declared twice")
        if size < 1:
            raise ValueError(f"layout {self.name}: slot {name!r}: size {size} must be >= 1")
        off = self.size
        self.slots.append(Slot(name, off, size, unit, doc, sub))
        self.size += size
        return off

    def slot(self, name: str) -> Slot:
        """The slot called ``name`` (KeyError naming the allowed ones otherwise)."""
        for s in self.slots:
            if s.name == name:
                return s
        raise KeyError(f"layout {self.name} has no slot {name!r}; slots: "
                       f"{[s.name for s in self.slots]}")

    @property
    def dtype(self) -> np.dtype:
        """Numpy structured dtype over the same memory (itemsize = 8 x size)."""
        fields = []
        for s in self.slots:
            if s.sub is not None:
                fields.append((s.name, s.sub.dtype))
            elif s.size == 1:
                fields.append((s.name, self.scalar))
            else:
                fields.append((s.name, self.scalar, (s.size,)))
        return np.dtype(fields)

    def view(self, a: np.ndarray) -> np.ndarray:
        """Named view of ``a`` (..., size) of this layout's scalar, C-contiguous in its last
        axis: a structured array of shape ``a.shape[:-1]`` sharing a's memory (writes go
        through).
        """
        if a.dtype != self.scalar or a.shape[-1] != self.size or a.strides[-1] != 8:
            raise ValueError(f"layout {self.name}: need an array of {self.scalar} with a "
                             f"contiguous last axis of {self.size}, got dtype {a.dtype}, shape "
                             f"{a.shape}")
        return a.view(self.dtype)[..., 0]

    def full(self, *lead: int, fill: float | int | None = None) -> np.ndarray:
        """A new array (*lead, size) of this layout's scalar filled with ``fill`` (default:
        NaN for float64, INT_UNSET for int64, the markers of an unwritten slot).
        """
        if fill is None:
            fill = INT_UNSET if self.scalar == np.int64 else np.nan
        return np.full((*lead, self.size), fill, dtype=self.scalar)

    def zeros(self, *lead: int) -> np.ndarray:
        """A new zero array (*lead, size) of this layout's scalar."""
        return np.zeros((*lead, self.size), dtype=self.scalar)

    def unset(self, a: np.ndarray) -> list[str]:
        """Names of the entries of ``a`` (size,) still holding the unwritten marker of
        :meth:`full` (or, for float64, any non-finite value).
        """
        bad = a == INT_UNSET if self.scalar == np.int64 else ~np.isfinite(a)
        names = self.names()
        return [names[i] for i in np.flatnonzero(bad)]

    def names(self) -> list[str]:
        """One name per entry (``theta[3]`` for entry 3 of slot ``theta``)."""
        out = []
        for s in self.slots:
            if s.sub is not None:
                out += [f"{s.name}.{n}" for n in s.sub.names()]
            elif s.size == 1:
                out.append(s.name)
            else:
                out += [f"{s.name}[{i}]" for i in range(s.size)]
        return out

    def table(self) -> list[tuple[int, str, int, str, str]]:
        """(offset, name, size, unit, description) per slot, for docs."""
        return [(s.offset, s.name, s.size, s.unit, s.doc) for s in self.slots]


# ---------------------------------------------------------------- continuous state (X) ---
TORSIONAL_NAMES = ("m", "1", "2", "3", "4", "w1", "w2", "v")
PLANAR_NAMES = ("x1", "y1", "z1", "x2", "y2", "z2", "x3", "y3", "z3")
# The 17 mechanical coordinates (8 angles, then 9 displacements) stand together, and their
# velocities in the same order after them: X_Q0 + j and X_QD0 + j are the position and
# velocity of coordinate j, so the integrator treats the mechanics as one block.
STATE = Layout("state")
X_ID = STATE.add("i_d", "A", "d-axis stator current")
X_IQ = STATE.add("i_q", "A", "q-axis stator current")
X_TH0 = STATE.add("theta", "rad", f"torsional angles {TORSIONAL_NAMES}", 8)
X_U0 = STATE.add("u", "m", f"shaft centroid displacements {PLANAR_NAMES}", 9)
X_OM0 = STATE.add("omega", "rad/s", "angular velocities of the torsional DOF", 8)
X_V0 = STATE.add("v", "m/s", "velocities of the planar DOF", 9)
N_STATE = STATE.size
N_MECH = X_U0 + 9 - X_TH0  # mechanical coordinates: positions X_Q0.., velocities X_QD0..
X_Q0, X_QD0 = X_TH0, X_OM0

# ------------------------------------------------------------- discrete controller (C) ---
CTRL = Layout("controller")
C_INT_W = CTRL.add("int_w", "N·m", "speed PI integrator")
C_INT_D = CTRL.add("int_d", "V", "d current PI integrator")
C_INT_Q = CTRL.add("int_q", "V", "q current PI integrator")
C_CMD_A = CTRL.add("cmd_a", "V", "alpha voltage command computed last period (applied this one)")
C_CMD_B = CTRL.add("cmd_b", "V", "beta voltage command computed last period")
C_UA = CTRL.add("u_a", "V", "alpha voltage commanded over the current period")
C_UB = CTRL.add("u_b", "V", "beta voltage commanded over the current period")
C_WREF = CTRL.add("w_ref", "rad/s", "speed reference (mechanical)")
C_ID_M = CTRL.add("i_d_meas", "A", "latest sample (end of each period): sensed d current")
C_IQ_M = CTRL.add("i_q_meas", "A", "latest sample: sensed q current")
C_ID_REF = CTRL.add("i_d_ref", "A", "d current reference")
C_IQ_REF = CTRL.add("i_q_ref", "A", "q current reference")
C_TH_E = CTRL.add("theta_e", "rad", "sampled rotor electrical angle")
C_W_M = CTRL.add("omega_m", "rad/s", "sampled mechanical speed")
C_VD = CTRL.add("v_d", "V", "d voltage command (after the limit)")
C_VQ = CTRL.add("v_q", "V", "q voltage command (after the limit)")
C_COMP_D = CTRL.add("comp_d", "V", "harmonic compensation voltage applied (input), d")
C_COMP_Q = CTRL.add("comp_q", "V", "harmonic compensation voltage applied (input), q")
C_TE_EST = CTRL.add("Te_est", "N·m", "torque estimated from the sampled currents")
C_TFF = CTRL.add("T_ff", "N·m", "torque demand fed forward this period (external input E_TFF)")
N_CTRL = CTRL.size

# ------------------------------------------------- the controller's integer state (IC) ---
ICTRL = Layout("controller, integers", np.int64)
IC_K = ICTRL.add("k", "-", "index of the current control period (time = k T_s)")
IC_SAT = ICTRL.add("sat", "-", "1 when the voltage limit was active this period, else 0")
N_ICTRL = ICTRL.size

# Status codes returned by the kernels
ST_OK, ST_NONFINITE, ST_OVERCURRENT, ST_MESH = 0, 1, 2, 3
STATUS_TEXT = {ST_OK: "ok", ST_NONFINITE: "state became non-finite",
               ST_OVERCURRENT: "phase current above the abort limit",
               ST_MESH: "mesh deflection beyond 20 half-backlashes (gears diverged)"}

# -------------------------------------------------------------- external inputs (E) ---
# External torques held over a control period, N·m, on each torsional DOF, positive in the
# DOF's driven direction (a load is negative); then the vehicle's torque demand.
E_TFF = len(TORSIONAL_NAMES)  # torque demand added to the speed loop's output (feed-forward), N·m
N_EXT = E_TFF + 1

# --------------------------------------------------------------- per-period record (R) ---
# Signals at the period start t_k = k T_s (except the counts, over the period).
RECORD = Layout("record")
R_T = RECORD.add("t", "s", "time of the period start")
R_TE = RECORD.add("Te", "N·m", "true electromagnetic torque, eq. 6 on the true currents")
R_ID = RECORD.add("i_d", "A", "true d current")
R_IQ = RECORD.add("i_q", "A", "true q current")
R_ID_M = RECORD.add("i_d_meas", "A", "sampled d current")
R_IQ_M = RECORD.add("i_q_meas", "A", "sampled q current")
R_SPEED = RECORD.add("speed", "rad/s", "sampled motor speed")
R_FM1 = RECORD.add("F_mesh1", "N", "dynamic mesh force stage 1 (normal, line of action)")
R_FM2 = RECORD.add("F_mesh2", "N", "dynamic mesh force stage 2")
R_FB0 = RECORD.add("F_bearing", "N", "bearing forces k u + c v, shafts 1-3 x (x, y, z)", 9)
R_ACC0 = RECORD.add("acc", "rad/s²", "angular accelerations of m, 1, 2, 3, 4", 5)
R_VD = RECORD.add("v_d", "V", "d voltage command incl. compensation")
R_VQ = RECORD.add("v_q", "V", "q voltage command incl. compensation")
R_COMP_D = RECORD.add("comp_d", "V", "compensation voltage, d")
R_COMP_Q = RECORD.add("comp_q", "V", "compensation voltage, q")
R_CONTACT_LOSS = RECORD.add("contact_loss", "-", "mechanical sub-steps of this period (of the "
                            "integrator in use) with a mesh inside its backlash (a count; "
                            "module docstring)")
R_TH_E = RECORD.add("theta_e", "rad", "sampled electrical angle")
R_ID_REF = RECORD.add("i_d_ref", "A", "d current reference")
R_IQ_REF = RECORD.add("i_q_ref", "A", "q current reference")
R_TE_EST = RECORD.add("Te_est", "N·m", "torque estimated from sampled currents")
N_REC = RECORD.size

# ------------------------------------------------------------------- auxiliary (A) ---
# Written by the right-hand side at every evaluation.
AUX = Layout("aux")
A_TE = AUX.add("Te", "N·m", "electromagnetic torque")
A_FM1 = AUX.add("F_mesh1", "N", "mesh force stage 1")
A_FM2 = AUX.add("F_mesh2", "N", "mesh force stage 2")
A_FB0 = AUX.add("F_bearing", "N", "bearing forces", 9)
A_DELTA1 = AUX.add("delta1", "m", "mesh deflection stage 1")
A_DELTA2 = AUX.add("delta2", "m", "mesh deflection stage 2")
N_AUX = AUX.size

# ------------------------------------------------------------- one gear mesh (M) ---
MESH = Layout("mesh")
M_RBP = MESH.add("r_bp", "m", "driving-gear base radius x cos(beta_b)")
M_RBG = MESH.add("r_bg", "m", "driven-gear base radius x cos(beta_b)")
M_KM = MESH.add("k_mean", "N/m", "mean mesh stiffness")
M_S = MESH.add("S", "-", "stiffness ratio")
M_CCOEF = MESH.add("c_coef", "sqrt(kg)", "2 zeta sqrt(m_e)")
M_EA = MESH.add("e_a", "m", "transmission-error amplitude")
M_CPHI = MESH.add("cos_phi", "-", "cos of the stiffness phase")
M_SPHI = MESH.add("sin_phi", "-", "sin of the stiffness phase")
M_B = MESH.add("b", "m", "half backlash")
M_NX = MESH.add("n_x", "-", "drive-flank line of action (force on the driven gear), x")
M_NY = MESH.add("n_y", "-", "line-of-action direction, y")
M_NZ = MESH.add("n_z", "-", "line-of-action direction, z")
M_CPHI0 = MESH.add("cos_phi0", "-", "cos of the TE phase")
M_SPHI0 = MESH.add("sin_phi0", "-", "sin of the TE phase")
MESH_BLOCK = MESH.size
IMESH = Layout("mesh, integers", np.int64)
IM_Z = IMESH.add("z_p", "-", "driving-gear teeth")

# ---------------------------------------------------------------------- params (P) ---
PARAMS = Layout("params")
P_RS = PARAMS.add("R_s", "ohm", "stator resistance")
P_LD = PARAMS.add("L_d", "H", "d inductance")
P_LQ = PARAMS.add("L_q", "H", "q inductance")
P_PSI = PARAMS.add("psi_f", "Wb", "PM flux linkage")
P_UDC = PARAMS.add("U_dc", "V", "DC-link voltage")
P_DU = PARAMS.add("du", "V", "dead-time + device error amplitude per phase")
P_ITH = PARAMS.add("i_th", "A", "current scale of the smoothed sign(i)")
P_DCA = PARAMS.add("dc_a", "V", "DC error of leg A")
P_DCB = PARAMS.add("dc_b", "V", "DC error of leg B")
P_DCC = PARAMS.add("dc_c", "V", "DC error of leg C")
P_OFFA = PARAMS.add("off_a", "A", "current-sensor offset, phase A")
P_OFFB = PARAMS.add("off_b", "A", "current-sensor offset, phase B")
P_KPD = PARAMS.add("kp_d", "V/A", "d current PI proportional gain")
P_KPQ = PARAMS.add("kp_q", "V/A", "q current PI proportional gain")
P_KID = PARAMS.add("ki_d", "V/(A·s)", "d current PI integral gain")
P_KIQ = PARAMS.add("ki_q", "V/(A·s)", "q current PI integral gain")
P_KPW = PARAMS.add("kp_w", "N·m·s/rad", "speed PI proportional gain")
P_KIW = PARAMS.add("ki_w", "N·m/rad", "speed PI integral gain")
P_KT = PARAMS.add("K_t", "N·m/A", "torque constant (i_d = 0)")
P_TMAX = PARAMS.add("T_max", "N·m", "torque-reference limit (peak torque)")
P_TS = PARAMS.add("T_s", "s", "control period")
P_DT = PARAMS.add("dt", "s", "integration step of the mechanics")
P_DELAY_COMP = PARAMS.add("delay_comp", "periods", "delay-compensation angle")
P_J0 = PARAMS.add("J", "kg·m²", f"inertias of {TORSIONAL_NAMES}", 8)
P_K1 = PARAMS.add("k_1", "N·m/rad", "input-shaft stiffness")
P_K2 = PARAMS.add("k_2", "N·m/rad", "intermediate-shaft stiffness")
P_KS = PARAMS.add("k_s", "N·m/rad", "half-shaft stiffness")
P_KW = PARAMS.add("k_w", "N·m/rad", "wheel stiffness")
P_C1 = PARAMS.add("c_1", "N·m·s/rad", "input-shaft damping")
P_C2 = PARAMS.add("c_2", "N·m·s/rad", "intermediate-shaft damping")
P_CS = PARAMS.add("c_s", "N·m·s/rad", "half-shaft damping")
P_CW = PARAMS.add("c_w", "N·m·s/rad", "wheel damping")
P_M0 = PARAMS.add("m_shaft", "kg", "shaft masses 1-3", 3)
P_KB0 = PARAMS.add("k_bearing", "N/m", "bearing stiffnesses 1-3", 3)
P_CB0 = PARAMS.add("c_bearing", "N·s/m", "bearing dampings 1-3", 3)
P_MESH1 = PARAMS.add("mesh1", "-", "stage-1 mesh", sub=MESH)
P_MESH2 = PARAMS.add("mesh2", "-", "stage-2 mesh", sub=MESH)
P_IABORT = PARAMS.add("i_abort", "A", "current magnitude that counts as physical failure")
P_IMAX = PARAMS.add("i_max", "A", "current limit of the reference law")
P_UREF = PARAMS.add("u_ref", "V", "steady-state voltage available to the references (field "
                    "weakening limit)")
P_EINV = PARAMS.add("e_inv", "V", "mean inverter error at large current (4 du / pi)")
P_NC1 = PARAMS.add("n_coast1", "-", "coast-flank line of action of stage 1 (x, y, z), force "
                   "on the driven gear", 3)
P_NC2 = PARAMS.add("n_coast2", "-", "coast-flank line of action of stage 2", 3)
N_PARAMS = PARAMS.size

# ------------------------------------------------------------ integer params (IP) ---
IPARAMS = Layout("params, integers", np.int64)
IP_POLE_PAIRS = IPARAMS.add("pole_pairs", "-", "pole pairs")
IP_MESH1 = IPARAMS.add("mesh1", "-", "stage-1 mesh", sub=IMESH)
IP_MESH2 = IPARAMS.add("mesh2", "-", "stage-2 mesh", sub=IMESH)
IP_NSUB = IPARAMS.add("n_sub", "-", "mechanical sub-steps per control period (T_s / dt, "
                      "validated by the simulator)")
IP_NSUB_E = IPARAMS.add("n_sub_e", "-", "electrical RK4 steps per control period of the "
                        "multirate integrator")
IP_NSUB_M = IPARAMS.add("n_sub_m", "-", "mechanical velocity-Verlet steps per control period "
                        "of the multirate integrator (a multiple of n_sub_e)")
IP_INTEGRATOR = IPARAMS.add("integrator", "-", "INTEGRATORS code of the scheme")
IP_FW = IPARAMS.add("field_weakening", "-", "1: field weakening beyond the voltage limit; 0: none")
IP_MTPA = IPARAMS.add("mtpa", "-", "1: MTPA references below the voltage limit; 0: i_d = 0")
N_IPARAMS = IPARAMS.size

# Integration schemes (IEDSParams.lower(integrator=...), Simulator(integrator=...); the code is
# ip[IP_INTEGRATOR]): the multirate default (electrical RK4 at 2 dt, mechanics velocity Verlet
# at 2 dt / 3) and the monolithic RK4 on all 36 states at dt (the reference).
INTEGRATORS = {"multirate": 0, "rk4": 1}
I_MULTIRATE, I_RK4 = INTEGRATORS["multirate"], INTEGRATORS["rk4"]

# Shaft and torsional DOF each gear sits on: (theta index, planar shaft index)
MESH1_P, MESH1_G = 1, 2  # gear 1 (shaft 1) drives gear 2 (shaft 2)
MESH2_P, MESH2_G = 3, 4  # gear 3 (shaft 2) drives gear 4 (shaft 3)

LAYOUTS = (STATE, CTRL, ICTRL, RECORD, AUX, MESH, IMESH, PARAMS, IPARAMS)
