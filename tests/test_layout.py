"""The declared layouts: contiguous allocation, named views, every parameter slot written,
and the generated offsets seen by numba as compile-time constants."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from numba import njit

from ieds_gym.envs import _kernels as K
from ieds_gym.physics import layout as L
from ieds_gym.physics.params import IEDSParams, ParameterError, paper_preset

ALL = [*L.LAYOUTS, K.LANE, K.ILANE, K.CONST, K.ICONST, K.OUT]


@pytest.mark.parametrize("lay", ALL, ids=lambda x: x.name)
def test_slots_tile_the_vector(lay):
    """Offsets are allocated back to back from 0: no gap, no overlap, size = sum of slots."""
    pos = 0
    for s in lay.slots:
        assert s.offset == pos, s.name
        pos += s.size
    assert pos == lay.size
    assert lay.dtype.itemsize == 8 * lay.size
    assert len(lay.names()) == lay.size


def test_generated_constants_match_their_slots():
    assert (L.X_ID, L.X_IQ, L.X_TH0, L.X_U0, L.X_OM0, L.X_V0, L.N_STATE) == (
        0, 1, 2, 10, 19, 27, 36)
    assert (L.X_Q0, L.X_QD0, L.N_MECH) == (L.X_TH0, L.X_OM0, 17)  # positions, then velocities
    assert L.P_MESH2 - L.P_MESH1 == L.MESH_BLOCK == L.MESH.size
    assert L.PARAMS.slot("mesh1").offset == L.P_MESH1
    assert L.RECORD.slot("F_bearing").offset == L.R_FB0
    assert L.RECORD.slot("F_bearing").size == 9
    assert L.IPARAMS.slot("mesh2").offset == L.IP_MESH2
    assert L.IP_MESH2 - L.IP_MESH1 == L.IMESH.size
    assert K.ILANE.slot("ic").offset == K.IS_IC and K.ICONST.slot("ip").offset == K.IK_IP


def test_integers_live_in_int64_layouts_only():
    """Every quantity that is an integer is declared in an int64 layout: none of the float64
    layouts still has a slot of the integer names, and each int64 one nests int64 blocks."""
    ints = {"pole_pairs", "z_p", "n_sub", "n_sub_e", "n_sub_m", "integrator", "field_weakening",
            "mtpa", "k", "sat", "idx", "count", "window", "seg", "n_seg", "status", "n_done",
            "last", "features_at", "coefficients_at"}
    for lay in ALL:
        names = {s.name for s in lay.slots}
        if lay.scalar == np.float64:
            assert not names & ints, (lay.name, names & ints)
        else:
            assert lay.scalar == np.int64 and lay.full().dtype == np.int64
    with pytest.raises(ValueError, match=r"block mesh, integers holds int64, this layout float64"):
        L.Layout("mixed").add("m", "-", sub=L.IMESH)


@pytest.mark.parametrize("params", [IEDSParams(), paper_preset()], ids=["default", "paper"])
@pytest.mark.parametrize("integrator", ["multirate", "rk4"])
def test_lower_writes_every_slot(params, integrator):
    """lower() starts both arrays from the unwritten markers (NaN, INT_UNSET) and must
    overwrite every slot: with a finite number, and with an integer that is not the marker."""
    p, ip = params.lower(10e-6, integrator)
    assert p.shape == (L.N_PARAMS,) and p.dtype == np.float64
    assert ip.shape == (L.N_IPARAMS,) and ip.dtype == np.int64
    assert not [n for n, v in zip(L.PARAMS.names(), p, strict=True) if not np.isfinite(v)]
    assert not [n for n, v in zip(L.IPARAMS.names(), ip, strict=True) if v == L.INT_UNSET]
    v, iv = L.PARAMS.view(p), L.IPARAMS.view(ip)
    assert iv["pole_pairs"] == params.motor.pole_pairs
    assert (iv["mesh1"]["z_p"], iv["mesh2"]["z_p"]) == (params.stage1.z_p, params.stage2.z_p)
    assert v["mesh2"]["k_mean"] == params.stage2.k_mean
    assert (iv["n_sub"], iv["n_sub_e"], iv["n_sub_m"]) == (10, 5, 15)
    assert iv["integrator"] == L.INTEGRATORS[integrator]
    assert (iv["field_weakening"], iv["mtpa"]) == (params.control.field_weakening,
                                                    params.control.mtpa)
    assert np.array_equal(v["J"][5:7], [params.drivetrain.J_w] * 2)


@pytest.mark.parametrize("which", ["PARAMS", "IPARAMS"])
def test_lower_refuses_a_slot_it_left_unwritten(monkeypatch, which):
    """A slot declared but not written by lower() (here: one added to a copy of the layout)
    is reported by name, for either array."""
    lay = copy.deepcopy(getattr(L, which))
    lay.add("forgotten", "-", "declared, never written")
    monkeypatch.setattr(L, which, lay)
    with pytest.raises(ParameterError, match=r"slots \['forgotten'\] of layout 'params"):
        IEDSParams().lower(10e-6)


def test_lower_refuses_a_fractional_integer_parameter():
    P = IEDSParams().with_overrides({"motor.pole_pairs": 4.5})
    with pytest.raises(ParameterError, match=r"motor.pole_pairs = 4.5: must be a whole number"):
        P.lower(10e-6)
    five = IEDSParams().with_overrides({"motor.pole_pairs": 5.0}).lower(10e-6)
    assert five.ip[L.IP_POLE_PAIRS] == 5


def test_lower_refuses_a_step_that_does_not_divide_the_period():
    with pytest.raises(ParameterError, match=r"dt = 3e-05 s does not divide the control period"):
        IEDSParams().lower(30e-6)


def test_named_views_share_memory():
    rec = np.zeros((4, L.N_REC))
    v = L.RECORD.view(rec)
    assert v.shape == (4,)
    v["F_bearing"][2, 5] = 7.0
    v["Te"][1] = 3.0
    assert rec[2, L.R_FB0 + 5] == 7.0 and rec[1, L.R_TE] == 3.0
    x = np.arange(L.N_STATE, dtype=float)
    xv = L.STATE.view(x)
    assert np.array_equal(xv["omega"], x[L.X_OM0:L.X_OM0 + 8])
    with pytest.raises(ValueError, match="contiguous last axis of 36"):
        L.STATE.view(np.zeros(35))
    ic = L.ICTRL.zeros(3)
    L.ICTRL.view(ic)["k"][1] = 7
    assert ic[1, L.IC_K] == 7
    with pytest.raises(ValueError, match="need an array of int64"):
        L.ICTRL.view(np.zeros((3, L.N_ICTRL)))


def test_numba_freezes_layout_constants():
    """The generated module-level offsets are compile-time constants inside a kernel: numba
    does not re-read them after compilation (so they cost nothing at run time)."""
    @njit
    def read(p):
        return p[L.P_RS]

    p = np.arange(L.N_PARAMS, dtype=float)
    assert read(p) == L.P_RS
    saved = L.P_RS
    try:
        L.P_RS = saved + 1  # a global changed after compilation is not seen
        assert read(p) == saved
    finally:
        L.P_RS = saved
