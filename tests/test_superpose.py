"""Superposition predictor (SPEC §5 item 5) on synthetic signals: known sums and
shifts, P2P in closed form, the α = ±1 periodicity, and `tribocell superpose`."""

import math

import numpy as np
import pytest
import xarray as xr

from tribocell.cli import main
from tribocell.config import Config
from tribocell.result import STEP_FIELDS, Result
from tribocell.signal import alpha_shift, periodic_part, superpose, superpose_p2p
from tribocell.store import write_result

TWO_PI = 2 * math.pi


def _steady(n_per_period=48, periods=2, start=1.0):
    return start + np.arange(n_per_period * periods + 1) / n_per_period


def test_periodic_part_removes_mean_and_folds_periods():
    t = _steady(48, 2)
    f = 0.2 + 0.03 * np.sin(TWO_PI * t) + 0.01 * np.cos(2 * TWO_PI * t)
    part = periodic_part(t, f)
    assert part.mean == pytest.approx(0.2, abs=1e-12)  # whole periods: the harmonics average out
    assert part.phase.size == 48 and np.all(np.diff(part.phase) > 0) and part.phase[0] == 0.0
    np.testing.assert_allclose(part(t), f - 0.2, atol=1e-12)  # samples reproduced, any period
    np.testing.assert_allclose(part(t + 5.0), part(t), atol=1e-12)


def test_periodic_part_averages_repeated_phases_and_needs_a_period():
    t = np.array([1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75])
    f = np.array([1.0, 0.0, -1.0, 0.0, 3.0, 0.0, -3.0, 0.0])  # two periods, different amplitudes
    part = periodic_part(t, f)
    np.testing.assert_allclose(part.values, [2.0, 0.0, -2.0, 0.0])
    with pytest.raises(ValueError, match="spans 0.5 periods"):
        periodic_part([1.0, 1.25, 1.5], [0.0, 1.0, 0.0])


def test_nonuniform_sampling_mean_is_the_period_average():
    rng = np.random.default_rng(3)
    t = np.sort(np.concatenate([[1.0, 2.0], 1 + rng.random(400)]))
    f = 0.5 + np.sin(TWO_PI * t)
    assert periodic_part(t, f).mean == pytest.approx(0.5, abs=2e-3)


@pytest.mark.parametrize("alpha", [0.0, 0.25, 0.5, -0.75, 1.0])
def test_known_sum_and_shift(alpha):
    """f̄ + A sin 2πτ + B sin 2π(τ + α/2): exact on the sample points when the shift is
    a whole number of steps (α = k/24 with 48 steps per period)."""
    t = _steady(48, 2)
    a, b, f_bar = 0.03, 0.02, 0.11
    asp = periodic_part(t, 0.13 + a * np.sin(TWO_PI * t))  # the bilateral mean is not used
    par = periodic_part(t, 0.10 + b * np.sin(TWO_PI * t))
    pred = superpose(f_bar, asp, par, alpha, t)
    expect = f_bar + a * np.sin(TWO_PI * t) + b * np.sin(TWO_PI * (t + alpha / 2))
    np.testing.assert_allclose(pred, expect, atol=1e-12)


def test_p2p_of_two_sinusoids_in_closed_form():
    """A sin x + B sin(x + φ) has amplitude √(A² + B² + 2AB cos φ); φ = 2π · α/2."""
    t = _steady(96, 2)
    a, b = 0.03, 0.02
    asp = periodic_part(t, a * np.sin(TWO_PI * t))
    par = periodic_part(t, b * np.sin(TWO_PI * t))
    alphas = np.linspace(-1, 1, 17)
    got = superpose_p2p(asp, par, alphas)
    expect = 2 * np.sqrt(a * a + b * b + 2 * a * b * np.cos(math.pi * alphas))
    np.testing.assert_allclose(got, expect, rtol=2e-3, atol=1e-4)  # linear interpolation, 96 points
    assert got[8] == pytest.approx(2 * (a + b), rel=1e-9)  # α = 0: in phase
    assert got[0] == pytest.approx(2 * (a - b), rel=1e-3)  # α = ±1: opposite phase, the minimum
    assert np.argmin(got) in (0, 16)


def test_alpha_plus_minus_one_coincide_and_prediction_is_2_periodic_in_alpha():
    t = _steady(40, 2)
    asp = periodic_part(t, 0.02 * np.cos(2 * TWO_PI * t) + 0.01 * np.sin(TWO_PI * t))
    par = periodic_part(t, 0.03 * np.sin(TWO_PI * t) ** 3)
    tt = np.linspace(0, 3, 301)
    np.testing.assert_allclose(superpose(0.1, asp, par, 1.0, tt), superpose(0.1, asp, par, -1.0, tt), atol=1e-12)
    np.testing.assert_allclose(superpose(0.1, asp, par, 0.3, tt), superpose(0.1, asp, par, -1.7, tt), atol=1e-12)
    assert not np.allclose(superpose(0.1, asp, par, 0.5, tt), superpose(0.1, asp, par, -0.5, tt), atol=1e-4)
    p = superpose_p2p(asp, par, [-1.0, 1.0, -0.3, 1.7])
    assert p[0] == pytest.approx(p[1], rel=1e-12) and p[2] == pytest.approx(p[3], rel=1e-12)
    assert alpha_shift(1.0) - alpha_shift(-1.0) == 1.0  # one full period


def test_sliding_left_mirrors_the_shift():
    t = _steady(32, 2)
    asp = periodic_part(t, np.sin(TWO_PI * t))
    par = periodic_part(t, np.sin(TWO_PI * t) + 0.5 * np.cos(2 * TWO_PI * t))
    tt = np.linspace(1, 2, 50)
    np.testing.assert_allclose(superpose(0, asp, par, 0.4, tt, direction=-1), superpose(0, asp, par, -0.4, tt))


def test_p2p_is_exact_for_the_interpolants():
    """The breakpoint evaluation equals a brute-force max − min on a very fine grid."""
    rng = np.random.default_rng(0)
    t1 = np.sort(np.concatenate([[0.0, 1.0], rng.random(13)]))
    t2 = np.sort(np.concatenate([[0.0, 1.0], rng.random(9)]))
    asp = periodic_part(t1, rng.normal(size=t1.size))
    par = periodic_part(t2, rng.normal(size=t2.size))
    fine = np.linspace(0, 1, 200001)
    slope = lambda s: np.abs(np.diff(np.append(s.values, s.values[0])) / np.diff(np.append(s.phase, 1)))
    miss = (slope(asp).max() + slope(par).max()) * (fine[1] - fine[0])  # what the grid may miss
    for alpha in (-0.9, -0.2, 0.37, 0.8):
        brute = superpose(0, asp, par, alpha, fine)
        got = superpose_p2p(asp, par, [alpha])[0]
        assert got >= brute.max() - brute.min() - 1e-12
        assert got <= brute.max() - brute.min() + 2 * miss


# --- from run directories ---------------------------------------------------------


def _write_run(path, mfc_of_t, passes=3.0, n=48):
    cfg = Config().with_overrides({"loading.passes": passes, "loading.steps_per_pass": n}).resolve()
    ramp = 3
    t = np.concatenate([np.zeros(ramp), np.arange(1, int(passes * n) + 1) / n])
    steps = {k: np.zeros(t.size) for k in STEP_FIELDS}
    steps.update(t_over_T=t, time=t * cfg.period, slide=t * cfg.cell.width, fy=np.ones(t.size),
                 mfc=np.where(t > 0, mfc_of_t(t), 0.0), newton_iterations=np.full(t.size, 3))
    steps["fx"] = steps["mfc"]
    write_result(Result(config=cfg, steps=steps, sliding=t > 0), path)
    return path


def test_superpose_command_from_three_runs(tmp_path, capsys):
    mean = _write_run(tmp_path / "uni", lambda t: 0.11 + 0 * t)
    asp = _write_run(tmp_path / "bi", lambda t: 0.12 + 0.03 * np.sin(TWO_PI * t))
    par = _write_run(tmp_path / "par", lambda t: 0.10 + 0.02 * np.sin(TWO_PI * t))
    out = tmp_path / "sp"
    argv = ["superpose", "--mean", str(mean), "--asperity", str(asp), "--particle", str(par),
            "--alphas", "9", "--out", str(out), "--figure", str(tmp_path / "sp.pdf")]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "smallest at α = -1" in text
    sp = xr.open_dataset(out / "superpose.nc", engine="h5netcdf").load()
    assert sp.attrs["f_bar"] == pytest.approx(0.11)
    np.testing.assert_allclose(sp["alpha"].values, np.linspace(-1, 1, 9))
    expect = 2 * np.sqrt(0.03**2 + 0.02**2 + 2 * 0.03 * 0.02 * np.cos(math.pi * sp["alpha"].values))
    np.testing.assert_allclose(sp["p2p_pred"].values, expect, rtol=5e-3)
    np.testing.assert_allclose(sp["mfc_pred"].mean("phase").values, 0.11, atol=1e-6)
    assert (tmp_path / "sp.pdf").read_bytes().startswith(b"%PDF")
    assert main(["superpose", "--mean", str(mean)]) == 1
    assert "--asperity" in capsys.readouterr().err
