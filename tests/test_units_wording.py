"""What the commands print carries the units of the joint it is about: a prismatic joint's
gains in N/m and N s/m, not the rotary N m/rad; values that are ratios to a fixed unit
inertia say so. The numbers checked are closed forms (Colgate's passivity limit)."""

from __future__ import annotations

import json

import pytest

import diffsim
from diffsim._cli import main
from diffsim._units import impedance_units, parameter_unit


def test_impedance_units_of_both_joint_types():
    rotary, prismatic = impedance_units("rotary"), impedance_units("prismatic")
    assert (rotary.stiffness, rotary.damping, rotary.inertia) == ("N m/rad", "N m s/rad", "kg m^2")
    assert (prismatic.stiffness, prismatic.damping, prismatic.inertia) == ("N/m", "N s/m", "kg")


def test_per_unit_inertia_units_say_the_ratio():
    assert parameter_unit("damping", "rotary", per_unit_inertia=True) == "N m s/rad / (kg m^2)"
    assert parameter_unit("gravity", "rotary", per_unit_inertia=True) == "N m / (kg m^2)"
    assert parameter_unit("inertia", "rotary", per_unit_inertia=True).startswith("1 (fixed")
    assert parameter_unit("stribeck_velocity", "rotary", per_unit_inertia=True) == "rad/s"
    assert parameter_unit("damping", "rotary") == "N m s/rad"


def test_passivity_of_the_emps_gains_in_prismatic_units_with_the_negative_limit_explained(
    tmp_path, capsys
):
    # The EMPS drive (published values): M = 95.1 kg, Fv = 203.5 N s/m; its K_d = 8557.4 N s/m
    # is far above b, so Colgate's K_p <= (b - |K_d|) / (T/2) is negative: no K_p is passive.
    joint = diffsim.Joint(inertia=95.1089, damping=203.5034, kind="prismatic")
    model = tmp_path / "emps.json"
    model.write_text(json.dumps(diffsim.model_document(joint)))
    args = ["passivity", str(model), "--rate", "1000", "--kp", "1370735", "--kd", "8557.4"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "N m" not in out and "rad" not in out and "kg m^2" not in out
    assert "inertia 95.1089 kg, damping b 203.503 N s/m" in out
    assert "K_p = 1.37074e+06 N/m, K_d = 8557.4 N s/m" in out
    limit = (203.5034 - 8557.4) / (1e-3 / 2)
    assert f"{limit:.6g} N/m" in out
    assert "negative: no stiffness is passive at this K_d" in out
    assert "|K_d| < b" in out


def test_passivity_limit_on_a_rotary_joint_is_the_closed_form(tmp_path, capsys):
    joint = diffsim.Joint(inertia=0.07, damping=0.42)
    model = tmp_path / "knee.json"
    model.write_text(json.dumps(diffsim.model_document(joint)))
    assert main(["passivity", str(model), "--rate", "1000", "--kp", "100", "--kd", "0.1"]) == 0
    out = capsys.readouterr().out
    assert f"{(0.42 - 0.1) / 0.5e-3:.6g} N m/rad" in out and "negative" not in out


@pytest.mark.parametrize("joint", ["rotary", "prismatic"])
def test_region_plot_axes_carry_the_joint_units(joint):
    import jax.numpy as jnp

    from tune import SampledLoop, regions_figure

    loop = SampledLoop(inertia=jnp.asarray(1.0), damping=jnp.asarray(2.0), sample_period=1e-3)
    figure = regions_figure(loop, kp=100.0, kd=5.0, human_stiffness=[100.0], joint=joint)
    ax = figure.axes[0]
    u = impedance_units(joint)
    assert ax.get_xlabel() == f"K_p [{u.stiffness}]" and ax.get_ylabel() == f"K_d [{u.damping}]"
    assert any("no K_p is passive" in t.get_text() for t in ax.texts)  # K_d 5 >= b 2
