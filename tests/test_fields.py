"""The one parameter-field helper (ieds_gym.physics.fields) and the one current-PI formula."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from baselines.gains import FFHCGains, QPMRGains, SpeedResonantGains, get_config
from baselines.loop_model import current_loop_matrices
from ieds_gym.physics import layout as L
from ieds_gym.physics.fields import ParameterError, param, spec_of, validate, with_overrides
from ieds_gym.physics.params import IEDSParams, paper_preset


@dataclass(frozen=True)
class Inner:
    gain: float = param(1.0, "V/A", "test", lo=0.0, hi=2.0, lo_open=True)
    mode: str = param("a", "-", "test", choices=("a", "b"))
    pair: tuple[float, float] = param((1.0, 2.0), "Hz", "test", lo=0.0)
    label: str = param("x", "-", "free text")

    def __post_init__(self) -> None:
        validate(self, "inner")


@dataclass(frozen=True)
class Outer:
    inner: Inner = dataclasses.field(default_factory=Inner)


@pytest.mark.parametrize("kw, match", [
    (dict(gain=0.0), r"inner.gain = 0.0 V/A is outside the allowed range \(0, 2\]"),
    (dict(gain=2.5), r"inner.gain = 2.5 V/A is outside the allowed range \(0, 2\]"),
    (dict(gain=math.inf), r"inner.gain = inf: must be finite \[V/A\]"),
    (dict(gain="1"), r"inner.gain = '1': must be a real number"),
    (dict(mode="c"), r"inner.mode = 'c'; allowed: \['a', 'b'\]"),
    (dict(pair=(1.0, -1.0)), r"inner.pair = -1.0 Hz is outside the allowed range \[0, inf\)"),
])
def test_validate_names_field_value_unit_and_range(kw, match):
    with pytest.raises(ParameterError, match=match):
        Inner(**kw)


def test_with_overrides_is_dotted_and_revalidates():
    o = with_overrides(Outer(), {"inner.gain": 1.5, "inner.mode": "b"})
    assert (o.inner.gain, o.inner.mode) == (1.5, "b")
    assert with_overrides(o, None) is o
    with pytest.raises(ParameterError, match=r"'inner.nope' is unknown; fields of 'inner'"):
        with_overrides(o, {"inner.nope": 1})
    with pytest.raises(ParameterError, match=r"group 'outer' .* unknown; allowed: \['inner'\]"):
        with_overrides(o, {"outer.gain": 1})
    with pytest.raises(ParameterError, match="use 'group.field'"):
        with_overrides(o, {"gain": 1})
    with pytest.raises(ParameterError, match="outside the allowed range"):
        with_overrides(o, {"inner.gain": 9.0})


@pytest.mark.parametrize("cls", [QPMRGains, FFHCGains, SpeedResonantGains])
def test_the_gains_use_the_helper(cls):
    ranged = [f for f in dataclasses.fields(cls) if spec_of(f) is not None
              and (spec_of(f).lo is not None or spec_of(f).choices is not None)]
    assert ranged, cls  # their ranges are declared on the fields
    f = ranged[0]
    bad = "nope" if spec_of(f).choices else (spec_of(f).lo - 1.0 if spec_of(f).lo is not None
                                             else None)
    with pytest.raises(ParameterError, match=f.name):
        cls(**{f.name: bad})


def test_current_pi_gains_are_one_formula_used_by_kernel_baselines_and_loop_model():
    p = paper_preset().with_overrides({"control.current_bandwidth_hz": 300.0})
    wc = 2.0 * math.pi * 300.0
    kp_d, kp_q, ki_d, ki_q = p.current_pi_gains
    assert (kp_d, kp_q, ki_d, ki_q) == (wc * p.motor.L_d, wc * p.motor.L_q, wc * p.motor.R_s,
                                        wc * p.motor.R_s)
    low = p.lower(10e-6).p
    assert (low[L.P_KPD], low[L.P_KPQ], low[L.P_KID], low[L.P_KIQ]) == p.current_pi_gains
    q = get_config("qpmr").qpmr
    assert q.k_r(p) == (q.kr_over_kp * kp_d, q.kr_over_kp * kp_q)
    F, _, G_ref, _ = current_loop_matrices(p, 2 * math.pi * 66.7)
    np.testing.assert_array_equal(np.diag(G_ref[2:4]), [kp_d, kp_q])
    assert isinstance(IEDSParams().current_pi_gains, tuple)
