"""Eq. 7-14 against values computed by hand (shared physics notes) and their closed forms."""
import math

import numpy as np
import pytest

from terrain_deform.core import explosion as ex
from terrain_deform.core.materials import material_preset


def test_eq7_pressure_is_force_per_area():
    assert ex.pressure(1000.0, 4.0) == 250.0


def test_eq8_decibels_round_trip_and_reference_points():
    assert ex.db_to_pressure(210.6) == pytest.approx(677.7e3, rel=1e-3)
    assert ex.db_to_pressure(207.46) == pytest.approx(472e3, rel=1e-3)
    assert ex.pressure_to_db(ex.db_to_pressure(190.0)) == pytest.approx(190.0)
    assert ex.pressure_to_db(2e-5) == pytest.approx(0.0)


@pytest.mark.parametrize("tons, shock_db, shock_pa", [
    (0.001, 190.59, 67.7e3), (1.0, 210.6, 677.7e3), (5000.0, 235.27, 11.60e6)])
def test_eq9_shock_pressure(tons, shock_db, shock_pa):
    assert ex.shock_pressure_db(tons) == pytest.approx(shock_db, abs=0.01)
    assert ex.db_to_pressure(ex.shock_pressure_db(tons)) == pytest.approx(shock_pa, rel=2e-3)


def test_eq9_grows_as_cube_root_of_charge():
    ratio = ex.db_to_pressure(ex.shock_pressure_db(8.0)) / ex.db_to_pressure(ex.shock_pressure_db(1.0))
    assert ratio == pytest.approx(2.0, rel=2e-3)


@pytest.mark.parametrize("tons, width", [(0.001, 0.7132), (1.0, 7.13232), (5000.0, 121.96)])
def test_eq10_crater_width(tons, width):
    assert ex.crater_width(tons) == pytest.approx(width, rel=1e-4)
    assert ex.CRATER_WIDTH_1T_M == pytest.approx(23.4 * 0.3048, rel=1e-6)


@pytest.mark.parametrize("tons, blast_pa, total_pa", [
    (1.0, 827.8e3, 1505.5e3), (5000.0, 27.34e6, 38.95e6)])
def test_eq11_eq12_blast_and_total_pressure(tons, blast_pa, total_pa):
    shock = ex.db_to_pressure(ex.shock_pressure_db(tons))
    assert ex.blast_wave_pressure(shock) == pytest.approx(blast_pa, rel=2e-3)
    assert ex.total_pressure(tons) == pytest.approx(total_pa, rel=2e-3)


def test_eq11_blast_equals_shock_at_the_papers_threshold():
    shock = ex.db_to_pressure(ex.BLAST_WAVE_THRESHOLD_DB)
    assert ex.blast_wave_pressure(shock) == pytest.approx(shock, rel=5e-3)
    below = ex.db_to_pressure(200.0)
    assert ex.blast_wave_pressure(below) < below


def test_eq13_repaired_is_a_pressure_falling_with_the_cube_of_distance():
    p_total, r_epi = 1.5e6, 0.9
    assert ex.pressure_at_distance(p_total, r_epi, r_epi) == pytest.approx(p_total)
    assert ex.pressure_at_distance(p_total, 2 * r_epi, r_epi) == pytest.approx(p_total / 8)
    assert ex.pressure_at_distance(p_total, 0.1 * r_epi, r_epi) == pytest.approx(p_total)
    # Units close: P_total * V_N / (4/3 pi x^3) is Pa * m^3 / m^3.
    volume = 4.0 / 3.0 * math.pi * r_epi ** 3
    x = 3.0
    expected = p_total * volume / (4.0 / 3.0 * math.pi * x ** 3)
    assert ex.pressure_at_distance(p_total, x, r_epi) == pytest.approx(expected)


def test_eq14_force_is_pressure_times_area_share():
    p_total, r_epi, width, count = 1.5e6, 0.9, 7.13, 500
    share = math.pi * width ** 2 / (4 * count)
    force = ex.particle_force(p_total, 2.0, r_epi, width, count)
    assert force == pytest.approx(ex.pressure_at_distance(p_total, 2.0, r_epi) * share)
    # The C particles together carry the crater area.
    assert share * count == pytest.approx(math.pi * width ** 2 / 4)


def test_yield_radius_scales_as_cube_root_and_reproduces_eq10_for_sand():
    sand = material_preset("sand")
    for tons in (0.001, 1.0, 5000.0):
        blast = ex.Blast(tons * 1000.0, sand)
        assert blast.pressure_at(blast.yield_radius_m) == pytest.approx(sand.bearing_capacity, rel=1e-9)
        width, depth = blast.predicted_crater(0.0)
        assert width == pytest.approx(ex.crater_width(tons), rel=1e-3)
        assert depth == pytest.approx(width / (2 * sand.blast_depth_attenuation))


def test_high_charge_predicts_smaller_crater_then_none():
    blast = ex.Blast(1000.0, material_preset("sand"))
    w0, _ = blast.predicted_crater(0.0)
    w1, _ = blast.predicted_crater(1.0)
    w2, d2 = blast.predicted_crater(3.0)
    assert w0 > w1 > 0.0
    assert w2 == 0.0 and d2 == 0.0


@pytest.mark.parametrize("tnt_kg", [1.0, 1000.0, 1.0e5, 5.0e6])
def test_crater_radii_stand_as_the_cratering_tables_coefficients(tnt_kg):
    """TM 5-855-1 surface bursts: 0.30 dry sand, 0.39 sandy clay, 0.46 wet clay, 0.15 pavement
    (m/kg^1/3); every charge craters every material, pavement too."""
    from terrain_deform.core.materials import CRATER_RADIUS_COEFFICIENTS
    sand = ex.Blast(tnt_kg, material_preset("sand")).yield_radius_m
    assert sand == pytest.approx(0.5 * ex.crater_width(tnt_kg / 1000.0), rel=1e-3)
    for name, coefficient in CRATER_RADIUS_COEFFICIENTS.items():
        radius = ex.Blast(tnt_kg, material_preset(name)).yield_radius_m
        assert radius / sand == pytest.approx(coefficient / CRATER_RADIUS_COEFFICIENTS["sand"], rel=1e-9)


def test_material_changes_crater_width():
    widths = {m: ex.Blast(1000.0, material_preset(m)).predicted_crater(0.0)[0]
              for m in ("mud", "sand", "asphalt")}
    assert widths["mud"] > widths["sand"] > widths["asphalt"]
    assert np.isfinite(list(widths.values())).all()
