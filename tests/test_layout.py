"""The declared layouts: contiguous allocation, named views, every parameter slot written,
and the generated offsets seen by numba as compile-time constants."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from ieds_gym.envs import _kernels as K
from ieds_gym.physics import layout as L
from ieds_gym.physics.params import IEDSParams, ParameterError, paper_preset


@pytest.mark.parametrize("lay", [*L.LAYOUTS, K.LANE, K.CONST, K.OUT], ids=lambda x: x.name)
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
    assert (L.X_ID, L.X_IQ, L.X_TH0, L.X_OM0, L.X_U0, L.X_V0, L.N_STATE) == (
        0, 1, 2, 10, 18, 27, 36)
    assert L.P_MESH2 - L.P_MESH1 == L.MESH_BLOCK == L.MESH.size
    assert L.PARAMS.slot("mesh1").offset == L.P_MESH1
    assert L.RECORD.slot("F_bearing").offset == L.R_FB0
    assert L.RECORD.slot("F_bearing").size == 9
    assert L.CTRL.slot("k").kind == "i" and L.PARAMS.slot("pole_pairs").kind == "i"


@pytest.mark.parametrize("params", [IEDSParams(), paper_preset()], ids=["default", "paper"])
def test_lower_writes_every_slot(params):
    """lower() starts from NaN and must overwrite every slot with a finite number."""
    p = params.lower(10e-6)
    assert p.shape == (L.N_PARAMS,)
    unset = [n for n, v in zip(L.PARAMS.names(), p, strict=True) if not np.isfinite(v)]
    assert not unset
    v = L.PARAMS.view(p)
    assert v["pole_pairs"] == params.motor.pole_pairs
    assert v["mesh2"]["k_mean"] == params.stage2.k_mean
    assert v["n_sub"] == 10
    assert np.array_equal(v["J"][5:7], [params.drivetrain.J_w] * 2)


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
