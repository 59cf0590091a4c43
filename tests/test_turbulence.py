"""Dryden turbulence: MIL-F-8785C table, exact discretization, spectra, frozen field, CSV/CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.linalg import expm
from scipy.signal import welch

from plant.turbulence import (
    DrydenParams,
    GustTrack,
    discrete_model,
    dryden_autocovariance,
    dryden_params,
    dryden_psd,
    generate,
    gust_at,
    gust_batch,
    main,
    make_gust_track,
    no_turbulence_track,
    shaping_model,
    turbulence_intensity_mps,
    write_turbulence_csv,
)

FT = 0.3048
V = 165.0  # the paper's cruise case: Mach 0.52 at 6000 m


@pytest.fixture(scope="module")
def severe():
    return dryden_params(6000.0, V, "severe")


@pytest.fixture(scope="module")
def long_series(severe):
    """1e5 s at 10 Hz: ~3e4 correlation times (L / V = 3.2 s), so ~1 % sampling error on variance."""
    dt = 0.1
    _, g = generate(severe, 100_000.0, dt, seed=20240)
    return dt, g


# --- MIL-F-8785C parameters -------------------------------------------------------------------


@pytest.mark.parametrize(
    "altitude_ft, light, moderate, severe_ftps",
    [(7500, 6.7, 10.1, 23.6), (15000, 4.6, 8.0, 22.1), (25000, 2.7, 6.6, 20.0), (35000, 0.4, 5.0, 16.0)],
)
def test_table_points_of_the_probability_of_exceedance_curves(altitude_ft, light, moderate, severe_ftps):
    for name, expected in (("light", light), ("moderate", moderate), ("severe", severe_ftps)):
        assert turbulence_intensity_mps(altitude_ft * FT, name) == pytest.approx(expected * FT, rel=1e-12)


def test_linear_interpolation_at_6000_m_gives_the_notes_values():
    got = [turbulence_intensity_mps(6000.0, name) for name in ("light", "moderate", "severe")]
    assert np.round(got, 2).tolist() == [1.13, 2.24, 6.44]
    # 6000 m = 19685 ft, between the 15000 ft and 25000 ft points
    frac = (6000.0 / FT - 15000.0) / 10000.0
    assert got[2] == pytest.approx((22.1 + frac * (20.0 - 22.1)) * FT, rel=1e-12)


def test_high_altitude_parameters_are_isotropic_with_1750_ft_scale_lengths(severe):
    assert severe.V_mps == V
    np.testing.assert_array_equal(severe.sigma_mps, np.full(3, severe.sigma_mps[0]))
    np.testing.assert_allclose(severe.L_m, 1750 * FT, rtol=1e-15)
    hdbk = dryden_params(6000.0, V, "severe", scale_lengths="mil-hdbk-1797")
    np.testing.assert_allclose(hdbk.L_m, [1750 * FT, 875 * FT, 875 * FT], rtol=1e-15)


def test_mil_hdbk_1797_spectra_equal_mil_f_8785c_above_2000_ft(severe):
    # The handbook halves L_v, L_w and writes its transverse spectra with 2 L_v: the same field.
    hdbk = dryden_params(6000.0, V, "severe", scale_lengths="mil-hdbk-1797")
    omega = np.logspace(-3, 2, 50)
    np.testing.assert_allclose(dryden_psd(hdbk, omega), dryden_psd(severe, omega), rtol=1e-14)
    np.testing.assert_array_equal(generate(hdbk, 10.0, 0.01, 3)[1], generate(severe, 10.0, 0.01, 3)[1])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(altitude_m=6000.0, airspeed_mps=V, intensity="extreme"), "intensity 'extreme'"),
        (dict(altitude_m=300.0, airspeed_mps=V, intensity="severe"), "300.0 m .*low-altitude"),
        (dict(altitude_m=30000.0, airspeed_mps=V, intensity="light"), "30000.0 m .*outside"),
        (dict(altitude_m=6000.0, airspeed_mps=0.0, intensity="light"), "airspeed_mps"),
        (dict(altitude_m=6000.0, airspeed_mps=V, intensity="light", scale_lengths="nasa"), "'nasa'"),
    ],
)
def test_bad_parameters_raise_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        dryden_params(**kwargs)


def test_bad_generation_inputs_raise(severe):
    for args, match in [((10.0, 0.0, 1), "dt_s"), ((-1.0, 0.1, 1), "duration_s"), ((10.0, 0.1, -3), "seed"),
                        ((10.0, 0.1, 1.5), "seed")]:
        with pytest.raises(ValueError, match=match):
            generate(severe, *args)
    with pytest.raises(ValueError, match="sigma_mps"):
        DrydenParams(sigma_mps=[1.0, -1.0, 1.0], L_m=[1.0, 1.0, 1.0], V_mps=1.0)


# --- analytic spectra and the exact discrete model ---------------------------------------------


def test_psd_is_one_sided_in_rad_per_s_and_integrates_to_sigma_squared(severe):
    for i in range(3):
        area, _ = quad(lambda w: dryden_psd(severe, [w])[0, i], 0.0, np.inf, limit=200)
        assert area == pytest.approx(severe.sigma_mps[i] ** 2, rel=1e-8)


def test_shaping_filters_reproduce_the_spectra_and_autocovariance(severe):
    model = shaping_model(severe)
    omega = np.logspace(-3, 2, 40)
    # Unit-intensity white noise: two-sided PSD of g is |H|^2, the one-sided PSD is |H|^2 / pi.
    for i in range(3):
        h = np.array([(model.C[i] @ np.linalg.solve(1j * w * np.eye(5) - model.A, model.B))[i] for w in omega])
        np.testing.assert_allclose(np.abs(h) ** 2 / np.pi, dryden_psd(severe, omega)[:, i], rtol=1e-10)
    lags = np.array([0.0, 0.5, 3.0, 10.0, 40.0])
    model_cov = np.array([np.diag(model.C @ expm(model.A * tau) @ model.P @ model.C.T) for tau in lags])
    np.testing.assert_allclose(model_cov, dryden_autocovariance(severe, lags), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dt", [1e-5, 1e-3, 0.01, 1.0, 100.0])
def test_discretization_is_exact_for_any_dt(severe, dt):
    model, disc = shaping_model(severe), discrete_model(severe, dt)
    q_d = disc.chol_q @ disc.chol_q.T
    p = model.P
    # stationary: the discrete recursion keeps the continuous covariance ...
    np.testing.assert_allclose(disc.phi @ p @ disc.phi.T + q_d, p, rtol=0, atol=1e-12 * np.abs(p).max())
    # ... and u's one-step transition is the Ornstein-Uhlenbeck one
    a = V / severe.L_m[0]
    assert disc.phi[0, 0] == pytest.approx(np.exp(-a * dt), rel=1e-13)
    assert q_d[0, 0] == pytest.approx(p[0, 0] * -np.expm1(-2 * a * dt), rel=1e-9)
    # lag-k covariance at the sample instants equals the continuous autocovariance
    lags = np.arange(4)
    cov = [np.diag(disc.c @ np.linalg.matrix_power(disc.phi, k) @ p @ disc.c.T) for k in lags]
    np.testing.assert_allclose(cov, dryden_autocovariance(severe, lags * dt), rtol=1e-9, atol=1e-12)


def test_backward_model_is_the_time_reverse_of_the_process(severe):
    p = shaping_model(severe).P
    fwd, bwd = discrete_model(severe, 0.05), discrete_model(severe, 0.05, reverse=True)
    # Cov(x_{k-1}, x_k) = P Phi^T, and the backward recursion is stationary with the same P
    np.testing.assert_allclose(bwd.phi @ p, p @ fwd.phi.T, atol=1e-12)
    q_b = bwd.chol_q @ bwd.chol_q.T
    np.testing.assert_allclose(bwd.phi @ p @ bwd.phi.T + q_b, p, atol=1e-12)


# --- statistics of generated series ---------------------------------------------------------


def test_sample_variance_within_5_percent(severe, long_series):
    _, g = long_series
    np.testing.assert_allclose(g.var(axis=0), severe.sigma_mps**2, rtol=0.05)
    np.testing.assert_allclose(g.mean(axis=0), 0.0, atol=0.05 * severe.sigma_mps[0])


def test_welch_psd_within_1_db_over_two_decades(severe, long_series):
    dt, g = long_series
    f_hz, s_hz = welch(g, fs=1.0 / dt, nperseg=2048, axis=0)  # ~980 segments
    # 0.01 Hz is 20 bins above DC (leakage-free); 1 Hz is far enough below Nyquist (5 Hz)
    # that the aliased 1/f^2 tail adds < 0.1 dB.
    band = (f_hz >= 0.01) & (f_hz <= 1.0)
    expected = 2.0 * np.pi * dryden_psd(severe, 2.0 * np.pi * f_hz[band])
    error_db = 10.0 * np.log10(s_hz[band] / expected)
    assert np.abs(error_db).max() < 1.0
    assert np.abs(error_db.mean(axis=0)).max() < 0.15  # no overall level bias


# --- the paper's printed filter (eq. 25-26, with its sqrt(1/pi)): turbulence.filter = "paper_eq25"


@pytest.fixture(scope="module")
def paper_series(severe):
    """The long series of the printed filter: same seed, same white noise."""
    params = dryden_params(6000.0, V, "severe", filter="paper_eq25")
    dt = 0.1
    return params, generate(params, 100_000.0, dt, seed=20240)[1]


def test_printed_filter_is_the_dryden_series_over_sqrt_pi(severe, long_series, paper_series):
    params, g = paper_series
    assert params.filter_gain == pytest.approx(1.0 / np.sqrt(np.pi), rel=1e-15)
    np.testing.assert_array_equal(params.sigma_mps, severe.sigma_mps)  # the intensity is the spec's
    np.testing.assert_allclose(g, long_series[1] / np.sqrt(np.pi), rtol=1e-12, atol=1e-12)
    assert dryden_params(6000.0, V, "severe").filter == "dryden"
    with pytest.raises(ValueError, match="shaping filter 'eq25'"):
        dryden_params(6000.0, V, "severe", filter="eq25")


def test_printed_filter_variance_is_sigma_squared_over_pi(severe, paper_series):
    _, g = paper_series
    np.testing.assert_allclose(g.var(axis=0), severe.sigma_mps**2 / np.pi, rtol=0.05)  # 3.63 m/s rms, severe


def test_printed_filter_psd_is_eq_22_24_over_pi(severe, paper_series):
    _, g = paper_series
    f_hz, s_hz = welch(g, fs=10.0, nperseg=2048, axis=0)
    band = (f_hz >= 0.01) & (f_hz <= 1.0)
    expected = 2.0 * np.pi * dryden_psd(severe, 2.0 * np.pi * f_hz[band]) / np.pi
    error_db = 10.0 * np.log10(s_hz[band] / expected)
    assert np.abs(error_db).max() < 1.0
    assert np.abs(error_db.mean(axis=0)).max() < 0.15


def test_lag_one_autocorrelation_of_u(severe, long_series):
    dt, g = long_series
    u = g[:, 0] - g[:, 0].mean()
    rho = np.dot(u[1:], u[:-1]) / np.dot(u, u)
    expected = np.exp(-V * dt / severe.L_m[0])
    assert discrete_model(severe, dt).phi[0, 0] == pytest.approx(expected, rel=1e-14)
    assert rho == pytest.approx(expected, abs=5e-4)  # ~3 standard errors


def test_seed_reproduces_bit_for_bit_and_seeds_differ(severe):
    t1, g1 = generate(severe, 20.0, 0.01, 7)
    t2, g2 = generate(severe, 20.0, 0.01, 7)
    np.testing.assert_array_equal(g1, g2)
    np.testing.assert_array_equal(t1, np.arange(2001) * 0.01)
    _, g3 = generate(severe, 20.0, 0.01, 8)
    assert not np.any(g1 == g3)
    # a shorter series is an exact prefix of a longer one with the same seed
    np.testing.assert_array_equal(generate(severe, 5.0, 0.01, 7)[1], g1[:501])


# --- frozen field along the hose --------------------------------------------------------------


def test_track_reference_series_is_the_generated_series(severe):
    track = make_gust_track(severe, 30.0, 0.01, 11, x_ref_m=-25.0, max_offset_m=40.0)
    _, g = generate(severe, 30.0, 0.01, 11)
    n_lead = round(-track.t0_s / track.dt_s)
    assert track.t0_s <= -40.0 / V and track.t0_s + (track.gust_T_mps.shape[0] - 1) * 0.01 >= 30.0 + 40.0 / V
    np.testing.assert_array_equal(track.gust_T_mps[n_lead : n_lead + g.shape[0]], g)
    # a longer lead does not change what the reference station sees
    longer = make_gust_track(severe, 30.0, 0.01, 11, x_ref_m=-25.0, max_offset_m=80.0)
    n2 = round(-longer.t0_s / longer.dt_s)
    np.testing.assert_array_equal(longer.gust_T_mps[n2 - n_lead : n2 + g.shape[0]],
                                  track.gust_T_mps[: n_lead + g.shape[0]])


def test_station_forward_sees_the_reference_series_later(severe):
    dt, x_ref = 0.01, -25.0
    track = make_gust_track(severe, 20.0, dt, 5, x_ref_m=x_ref, max_offset_m=50.0)
    dx = V * 7 * dt  # 7 samples of convection
    times = np.linspace(0.0, 19.0, 97)
    for t in times:
        ahead = gust_at(track, t, x_ref + dx)
        later = gust_at(track, t + dx / V, x_ref)
        np.testing.assert_allclose(ahead, later, rtol=0, atol=1e-12)
    # at grid times the forward station reads the reference sample 7 rows later
    n_lead = round(-track.t0_s / dt)
    k = 300
    np.testing.assert_allclose(gust_at(track, k * dt, x_ref + dx), track.gust_T_mps[n_lead + k + 7], atol=1e-12)


def test_backward_extension_has_the_process_statistics(severe):
    # Stations aft of the reference read the track before t = 0: a long past must be stationary
    # Dryden turbulence too (variance, one-step correlation of u and v).
    dt = 0.1
    track = make_gust_track(severe, 0.0, dt, 99, max_offset_m=V * 100_000.0)
    n_lead = round(-track.t0_s / dt)
    past = track.gust_T_mps[:n_lead]
    np.testing.assert_allclose(past.var(axis=0), severe.sigma_mps**2, rtol=0.05)
    centred = past - past.mean(axis=0)
    rho = np.sum(centred[1:] * centred[:-1], axis=0) / np.sum(centred**2, axis=0)
    expected = dryden_autocovariance(severe, [dt])[0] / severe.sigma_mps**2
    np.testing.assert_allclose(rho, expected, atol=5e-4)


def test_lookup_interpolates_linearly_and_clamps():
    values = np.column_stack([np.arange(5.0), -2.0 * np.arange(5.0), np.full(5, 3.0)])
    track = GustTrack(t0_s=-1.0, dt_s=0.5, gust_T_mps=values, V_mps=100.0, x_ref_m=0.0)
    # tau = t + x / V; row index = (tau + 1) / 0.5
    assert gust_at(track, 0.0, 0.0) == pytest.approx((2.0, -4.0, 3.0))
    assert gust_at(track, 0.1, 0.0) == pytest.approx((2.2, -4.4, 3.0))
    assert gust_at(track, 0.0, 10.0) == pytest.approx((2.2, -4.4, 3.0))  # 10 m forward = 0.1 s later
    assert gust_at(track, -50.0, 0.0) == (0.0, 0.0, 3.0)
    assert gust_at(track, 50.0, 0.0) == (4.0, -8.0, 3.0)
    x = np.array([-500.0, -10.0, 0.0, 25.0, 1e4])
    out = np.empty((5, 3))
    gust_batch(track, 0.3, x, out)
    np.testing.assert_array_equal(out, [gust_at(track, 0.3, xi) for xi in x])
    assert np.all(np.isnan(gust_at(track, np.nan, 0.0)))  # a bad time is not silently clamped


def test_no_turbulence_track_is_zero_everywhere():
    track = no_turbulence_track()
    out = np.full((3, 3), np.nan)
    gust_batch(track, 12.5, np.array([-30.0, 0.0, 4.0]), out)
    np.testing.assert_array_equal(out, 0.0)
    assert gust_at(track, -1e6, 1e6) == (0.0, 0.0, 0.0)


# --- CSV and command line ---------------------------------------------------------------------


def test_csv_columns_units_and_values(tmp_path, severe):
    path = tmp_path / "gust.csv"
    summary = write_turbulence_csv(path, 6000.0, V, "severe", 12.0, 0.01, 7)
    lines = path.read_text().splitlines()
    assert lines[0] == "t_s,u_mps,v_mps,w_mps"
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    t, g = generate(severe, 12.0, 0.01, 7)
    assert data.shape == (1201, 4) and summary["samples"] == 1201
    np.testing.assert_allclose(data[:, 0], t, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(data[:, 1:], g, rtol=1e-9, atol=1e-12)
    assert summary["sigma_mps"]["w"] == severe.sigma_mps[2]
    assert summary["sample_std_mps"]["v"] == pytest.approx(g[:, 1].std(), rel=1e-12)


def test_main_json_summary(tmp_path, capsys):
    out = tmp_path / "t.csv"
    argv = ["--altitude-m", "6000", "--airspeed-mps", "165", "--intensity", "severe",
            "--duration-s", "20", "--dt-s", "0.01", "--seed", "7", "--out", str(out), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["sigma_mps"]["u"] == pytest.approx(6.4362, abs=1e-4)
    assert summary["scale_length_m"]["u"] == pytest.approx(533.4)
    assert summary["samples"] == 2001 and out.exists()
    assert set(summary["sample_std_mps"]) == {"u", "v", "w"}


def test_main_printed_filter_writes_the_series_over_sqrt_pi(tmp_path, capsys):
    argv = ["--altitude-m", "6000", "--airspeed-mps", "165", "--intensity", "severe",
            "--duration-s", "5", "--dt-s", "0.01", "--seed", "7", "--json"]
    assert main(argv + ["--out", str(tmp_path / "d.csv")]) == 0
    assert main(argv + ["--out", str(tmp_path / "p.csv"), "--filter", "paper_eq25"]) == 0
    summaries = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [s["filter"] for s in summaries] == ["dryden", "paper_eq25"]
    d, p = (np.loadtxt(tmp_path / f, delimiter=",", skiprows=1) for f in ("d.csv", "p.csv"))
    np.testing.assert_allclose(p[:, 1:], d[:, 1:] / np.sqrt(np.pi), rtol=1e-8, atol=1e-9)  # 10-digit CSV


def test_main_reports_bad_intensity_on_stderr(tmp_path, capsys):
    argv = ["--altitude-m", "6000", "--airspeed-mps", "165", "--intensity", "violent",
            "--duration-s", "1", "--dt-s", "0.01", "--seed", "7", "--out", str(tmp_path / "x.csv")]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "intensity 'violent'" in captured.err
